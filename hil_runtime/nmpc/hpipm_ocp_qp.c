/* Direct binding of HPIPM for the RTI engine (rti.py): one call per tick evaluates the compiled
 * model function, checks it, condenses and solves the QP and applies the step.
 *
 * Why by hand: casadi's conic("hpipm") re-creates HPIPM's dimensions, QP, solution, argument
 * and workspace (malloc + create) on every call and converts the sparse QP to stage blocks,
 * which costs ~150 us per tick on the traction OCP (N = 10) while HPIPM's iterations take
 * ~20 us; casadi's code generation of that conic fails on the second call (min-step status
 * from stale workspace) in casadi 3.8.2; and neither offers HPIPM's condensing. This file
 * creates everything once and per tick only copies the stage blocks (laid out per stage by the
 * fused casadi function) into HPIPM. It compiles against either HPIPM: the casadi wheel's (a fork
 * whose API has one soft-constraint count per stage and idxs_rev) or upstream's as acados ships it
 * (HIL_HPIPM_UPSTREAM: nsbx/nsbu/nsg and the partially condensed QP in expand_sol); hpipm_direct.py
 * picks the BLASFEO/HPIPM build (blas_builds.py).
 *
 * Stage data (column-major, the layout of rti.build_stage_function's outputs), nz = nx + nu:
 *   Hs  nz x nz*N   [Q S'; S R] per stage        HN  nx x nx
 *   gs  nz x N      [q; r]                       gN  nx
 *   Gs  nx x nz*N   [A B]                        gaps nx x N   (b_k: dx+ = A dx + B du + b)
 *   Cs  ng x nz*N   [C D]                        lcs, ucs ng x N
 *   lbs, ubs nz x N [x bounds; u bounds]         lbN, ubN nx
 * Stage 0's state is fixed (lbx = ubx = the measured initial state, dx0). With ``elim_x0`` it is
 * eliminated (HPIPM's stage 0 has no state; A0 dx0, S0 dx0 and C0 dx0 move into b0, r0 and the
 * bounds of g0): fewer variables and no equality-as-box, so fewer IPM iterations; otherwise it
 * is a box with lb = ub. Stages 1..N bound the states listed in idxbx (may be none); every
 * stage bounds all nu inputs.
 * Condensing: 0 none (HPIPM's OCP IPM on N stages), 1 partial (d_part_cond to N2 stages, then
 * the OCP IPM), 2 full (d_cond to one dense QP of the inputs, then the dense IPM).
 * Soft slacks (ns_u > 0, slacks.py): the trailing ns_u inputs are pure slacks (eps >= 0, own cost
 * row, linear in the path-constraint rows soft_row names, not in the dynamics); HPIPM's QP then has
 * nu - ns_u inputs and each such row is soft. With t = du_s - lb_s >= 0 (eps in scaled units) and
 * c the row's coefficient of du_s: lg - c lb_s <= C dz + D dv + c t <= ug - c lb_s, so the side c t
 * relaxes gets HPIPM's slack |c| t, cost Z = H_ss / c^2 and z = (H_ss lb_s + g_s) / |c| (the other
 * side the same Z, z = 0); the step recovers t as the largest of its rows' slacks over |c|.
 * Merged rows (merged_into, slacks.py): a row i merged into an earlier row p of the same slack (the same
 * expression, coefficient -c against p's c) is no row of HPIPM's QP: p's row carries both, with the bounds
 * the tighter of the two on each side and z on the side each relaxes; HPIPM's QP has ngq <= ng rows (C and
 * D then copied per tick into compact blocks), and the step reads each original row's slack from its HPIPM row.
 * Output dw = [dx_0 du_0 ... dx_{N-1} du_{N-1} dx_N] and info = [status, iterations,
 * max constraint violation of dw (dynamics, general and box constraints), res_stat, res_comp].
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "hpipm_d_cond.h"
#include "hpipm_d_dense_qp.h"
#include "hpipm_d_dense_qp_dim.h"
#include "hpipm_d_dense_qp_ipm.h"
#include "hpipm_d_dense_qp_sol.h"
#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp_ipm.h"
#include "hpipm_d_ocp_qp_sol.h"
#include "hpipm_d_part_cond.h"

typedef long long cs_int;   /* casadi_int of the generated code (checked from Python) */
typedef int (*cs_fun)(const double **arg, double **res, cs_int *iw, double *w, int mem);
typedef int (*cs_work)(cs_int *sz_arg, cs_int *sz_res, cs_int *sz_iw, cs_int *sz_w);

#define MAX_ALLOCS 128

/* One compiled casadi function with its argument, result and work arrays. */
typedef struct {
    cs_fun fun;
    const double **arg;
    double **res, *w;
    cs_int *iw;
} cs_call;

typedef struct {
    int N, nx, nu, ng, nbx_mid, cond, N2, elim;
    int nu_q, ns_u, nsg;                    /* QP inputs, trailing slack inputs, soft rows of HPIPM's QP */
    int *soft_row, *soft_list;              /* per h row: slack or -1; HPIPM's soft rows (its row indices) */
    int ngq, n_srow;                        /* HPIPM's rows per stage (merged rows out); original soft rows */
    int *q_row, *q_partner, *row_q;         /* HPIPM row -> original row, the row merged into it or -1; inverse */
    int *srow, *srow_j;                     /* original soft rows, each one's soft index in HPIPM's QP */
    double *Cq;                             /* compact [C D] per stage (ngq rows) where rows are merged */
    double *Zl, *Zu, *zl, *zu, *ls0, *lgc, *ugc, *slv, *suv;
    double **hZl, **hZu, **hzl, **hzu, **hls;
    int *nsg_v, **hidxs, **hidxs_rev;
    void *allocs[MAX_ALLOCS];
    int n_allocs;
    int *nx_v, *nu_v, *nbx_v, *nbu_v, *ng_v, *ns_v;
    int *idxbx0, *idxbx_mid, *idxbu, *block_size;
    struct d_ocp_qp_dim dim, dim2;          /* the stage QP; the partially condensed one */
    struct d_ocp_qp qp, qp2;
    struct d_ocp_qp_sol sol, sol2;
    struct d_ocp_qp_ipm_arg arg;            /* OCP IPM (on qp or qp2) */
    struct d_ocp_qp_ipm_ws ws;
    struct d_part_cond_qp_arg pc_arg;
    struct d_part_cond_qp_ws pc_ws;
    struct d_dense_qp_dim ddim;
    struct d_dense_qp dqp;
    struct d_dense_qp_sol dsol;
    struct d_dense_qp_ipm_arg darg;
    struct d_dense_qp_ipm_ws dws;
    struct d_cond_qp_arg c_arg;
    struct d_cond_qp_ws c_ws;
    double *Q, *S, *R, *lbx, *ubx;          /* per-stage copies (non-contiguous in the input) */
    double *b0, *r0, *lg0, *ug0;            /* stage 0 with x0 eliminated */
    double **hA, **hB, **hb, **hQ, **hS, **hR, **hq, **hr, **hlbx, **hubx, **hlbu, **hubu;
    double **hC, **hD, **hlg, **hug;
    int **hidxbx, **hidxbu;
    /* bound data: pointers registered once by hil_qp_bind */
    const double *Hs, *HN, *gs, *gN, *Gs, *gaps, *Cs, *lcs, *ucs, *lbs, *ubs, *lbN, *ubN;
    double *dw, *info;
    /* the fused tick (hil_qp_bind_model): model function, its work arrays, the trajectories */
    cs_call model;
    double *X, *U;
    const double *sx, *su;
    double feas_tol;
    /* the state predictor run first in the tick (hil_qp_bind_pre): x0 <- clipped prediction, or the measured
     * state when the prediction is not finite */
    cs_call pre;
    double *x0;
    const double *x_pred, *x_meas, *x_lo, *x_hi;
    /* the stage inputs run before all else in the tick (hil_qp_bind_inputs): a compiled function that writes
     * the OCP's per-stage parameters and bounds from a few numbers, then strided copies of its results */
    cs_call inputs;
    int n_copy;
    const double **cp_src;
    double **cp_dst;
    int *cp_sstride, *cp_dstride, *cp_n, *cp_op;
} hil_qp;

static void *take(hil_qp *s, size_t n) {
    if (s->n_allocs >= MAX_ALLOCS) return NULL;
    void *p = calloc(1, n ? n : 1);
    if (p) s->allocs[s->n_allocs++] = p;
    return p;
}

void hil_qp_free(hil_qp *s) {
    if (!s) return;
    for (int i = 0; i < s->n_allocs; ++i) free(s->allocs[i]);
    free(s);
}

static int set_options(hil_qp *s, int n_opt, char **names, const double *values, const int *is_int) {
    for (int i = 0; i < n_opt; ++i) {
        int iv = (int)values[i];
        double dv = values[i];
        void *v = is_int[i] ? (void *)&iv : (void *)&dv;
        if (s->cond == 2) d_dense_qp_ipm_arg_set(names[i], v, &s->darg);
        else d_ocp_qp_ipm_arg_set(names[i], v, &s->arg);
    }
    return 0;
}

/* mode: 0 speed_abs, 1 speed, 2 balance, 3 robust (HPIPM's defaults for that mode), then n_opt
 * options by HPIPM's argument names (d_ocp_qp_ipm_arg_set / d_dense_qp_ipm_arg_set), integer
 * ones where is_int. cond: 0 none, 1 partial to N2 stages, 2 full. elim: eliminate x0. */
hil_qp *hil_qp_create(int N, int nx, int nu, int ng, int nbx_mid, const int *idxbx_mid, int mode,
                      int n_opt, char **opt_names, const double *opt_values, const int *opt_is_int,
                      int cond, int N2, int elim, int ns_u, const int *soft_row, const int *merged_into) {
    hil_qp *s = calloc(1, sizeof(hil_qp));
    if (!s) return NULL;
    int n1 = N + 1;
    s->N = N; s->nx = nx; s->nu = nu; s->ng = ng; s->nbx_mid = nbx_mid;
    s->cond = cond; s->N2 = N2 < 1 ? 1 : (N2 > N ? N : N2); s->elim = elim;
    s->ns_u = ns_u > 0 ? ns_u : 0; s->nu_q = nu - s->ns_u;
    s->soft_row = take(s, (ng + 1) * sizeof(int)); s->soft_list = take(s, (ng + 1) * sizeof(int));
    s->q_row = take(s, (ng + 1) * sizeof(int)); s->q_partner = take(s, (ng + 1) * sizeof(int));
    s->row_q = take(s, (ng + 1) * sizeof(int));
    s->srow = take(s, (ng + 1) * sizeof(int)); s->srow_j = take(s, (ng + 1) * sizeof(int));
    s->nsg_v = take(s, n1 * sizeof(int));
    if (!s->nsg_v) { hil_qp_free(s); return NULL; }
    for (int i = 0; i < ng; ++i) {
        s->soft_row[i] = s->ns_u ? soft_row[i] : -1;
        int p = (s->ns_u && merged_into) ? merged_into[i] : -1;
        if (p >= 0 && p < i && s->q_partner[s->row_q[p]] < 0) {   /* p: an earlier row not merged yet */
            s->row_q[i] = s->row_q[p];
            s->q_partner[s->row_q[p]] = i;
        } else {
            s->row_q[i] = s->ngq;
            s->q_row[s->ngq] = i; s->q_partner[s->ngq] = -1;
            if (s->soft_row[i] >= 0) s->soft_list[s->nsg++] = s->ngq;
            s->ngq++;
        }
    }
    for (int i = 0; i < ng; ++i) if (s->soft_row[i] >= 0) {   /* each original soft row's HPIPM soft index */
        int j = 0;
        while (s->soft_list[j] != s->row_q[i]) ++j;
        s->srow[s->n_srow] = i; s->srow_j[s->n_srow++] = j;
    }
    s->nx_v = take(s, n1 * sizeof(int)); s->nu_v = take(s, n1 * sizeof(int));
    s->nbx_v = take(s, n1 * sizeof(int)); s->nbu_v = take(s, n1 * sizeof(int));
    s->ng_v = take(s, n1 * sizeof(int)); s->ns_v = take(s, n1 * sizeof(int));
    s->idxbx0 = take(s, nx * sizeof(int)); s->idxbx_mid = take(s, (nbx_mid + 1) * sizeof(int));
    s->idxbu = take(s, nu * sizeof(int)); s->block_size = take(s, (N + 1) * sizeof(int));
    if (!s->block_size) { hil_qp_free(s); return NULL; }
    for (int i = 0; i < nx; ++i) s->idxbx0[i] = i;
    for (int i = 0; i < nbx_mid; ++i) s->idxbx_mid[i] = idxbx_mid[i];
    for (int i = 0; i < nu; ++i) s->idxbu[i] = i;
    for (int k = 0; k < n1; ++k) {
        s->nx_v[k] = (k == 0 && elim) ? 0 : nx;
        s->nu_v[k] = k < N ? s->nu_q : 0;
        s->nbx_v[k] = k == 0 ? (elim ? 0 : nx) : nbx_mid;
        s->nbu_v[k] = k < N ? s->nu_q : 0;
        s->ng_v[k] = k < N ? s->ngq : 0;
        s->nsg_v[k] = k < N ? s->nsg : 0;
    }
    d_ocp_qp_dim_create(N, &s->dim, take(s, d_ocp_qp_dim_memsize(N)));
#ifdef HIL_HPIPM_UPSTREAM
    d_ocp_qp_dim_set_all(s->nx_v, s->nu_v, s->nbx_v, s->nbu_v, s->ng_v, s->ns_v, s->ns_v, s->nsg_v, &s->dim);
#else
    d_ocp_qp_dim_set_all(s->nx_v, s->nu_v, s->nbx_v, s->nbu_v, s->ng_v, s->nsg_v, &s->dim);
#endif
    d_ocp_qp_create(&s->dim, &s->qp, take(s, d_ocp_qp_memsize(&s->dim)));
    d_ocp_qp_sol_create(&s->dim, &s->sol, take(s, d_ocp_qp_sol_memsize(&s->dim)));
    if (cond == 0 || cond == 1) {
        struct d_ocp_qp_dim *d = &s->dim;
        if (cond == 1) {
            int N2_ = s->N2;
            d_part_cond_qp_compute_block_size(N, N2_, s->block_size);
            d_ocp_qp_dim_create(N2_, &s->dim2, take(s, d_ocp_qp_dim_memsize(N2_)));
            d_part_cond_qp_compute_dim(&s->dim, s->block_size, &s->dim2);
            d_part_cond_qp_arg_create(N2_, &s->pc_arg, take(s, d_part_cond_qp_arg_memsize(N2_)));
            d_part_cond_qp_arg_set_default(&s->pc_arg);
            /* RTI with a Gauss-Newton Hessian reads the primal step only: no multipliers expanded */
            d_part_cond_qp_arg_set_comp_dual_sol_eq(0, &s->pc_arg);
            d_part_cond_qp_arg_set_comp_dual_sol_ineq(0, &s->pc_arg);
            d_part_cond_qp_ws_create(&s->dim, s->block_size, &s->dim2, &s->pc_arg, &s->pc_ws,
                                     take(s, d_part_cond_qp_ws_memsize(&s->dim, s->block_size, &s->dim2, &s->pc_arg)));
            d_ocp_qp_create(&s->dim2, &s->qp2, take(s, d_ocp_qp_memsize(&s->dim2)));
            d_ocp_qp_sol_create(&s->dim2, &s->sol2, take(s, d_ocp_qp_sol_memsize(&s->dim2)));
            d = &s->dim2;
        }
        d_ocp_qp_ipm_arg_create(d, &s->arg, take(s, d_ocp_qp_ipm_arg_memsize(d)));
        d_ocp_qp_ipm_arg_set_default((enum hpipm_mode)mode, &s->arg);
        set_options(s, n_opt, opt_names, opt_values, opt_is_int);
        d_ocp_qp_ipm_ws_create(d, &s->arg, &s->ws, take(s, d_ocp_qp_ipm_ws_memsize(d, &s->arg)));
    } else {
        d_dense_qp_dim_create(&s->ddim, take(s, d_dense_qp_dim_memsize()));
        d_cond_qp_compute_dim(&s->dim, &s->ddim);
        d_cond_qp_arg_create(&s->c_arg, take(s, d_cond_qp_arg_memsize()));
        d_cond_qp_arg_set_default(&s->c_arg);
        d_cond_qp_arg_set_comp_dual_sol_eq(0, &s->c_arg);     /* primal step only, as above */
        d_cond_qp_arg_set_comp_dual_sol_ineq(0, &s->c_arg);
        d_cond_qp_ws_create(&s->dim, &s->c_arg, &s->c_ws, take(s, d_cond_qp_ws_memsize(&s->dim, &s->c_arg)));
        d_dense_qp_create(&s->ddim, &s->dqp, take(s, d_dense_qp_memsize(&s->ddim)));
        d_dense_qp_sol_create(&s->ddim, &s->dsol, take(s, d_dense_qp_sol_memsize(&s->ddim)));
        d_dense_qp_ipm_arg_create(&s->ddim, &s->darg, take(s, d_dense_qp_ipm_arg_memsize(&s->ddim)));
        d_dense_qp_ipm_arg_set_default((enum hpipm_mode)mode, &s->darg);
        set_options(s, n_opt, opt_names, opt_values, opt_is_int);
        d_dense_qp_ipm_ws_create(&s->ddim, &s->darg, &s->dws, take(s, d_dense_qp_ipm_ws_memsize(&s->ddim, &s->darg)));
    }
    if (s->ngq < ng) s->Cq = take(s, N * s->ngq * (nx + s->nu_q) * sizeof(double) + sizeof(double));
    s->Q = take(s, n1 * nx * nx * sizeof(double));
    s->S = take(s, n1 * nu * nx * sizeof(double) + sizeof(double));
    s->R = take(s, n1 * nu * nu * sizeof(double) + sizeof(double));
    s->lbx = take(s, n1 * nx * sizeof(double)); s->ubx = take(s, n1 * nx * sizeof(double));
    s->b0 = take(s, nx * sizeof(double)); s->r0 = take(s, (nu + 1) * sizeof(double));
    s->lg0 = take(s, (ng + 1) * sizeof(double)); s->ug0 = take(s, (ng + 1) * sizeof(double));
    size_t pp = n1 * sizeof(double *);
    s->hA = take(s, pp); s->hB = take(s, pp); s->hb = take(s, pp); s->hQ = take(s, pp); s->hS = take(s, pp);
    s->hR = take(s, pp); s->hq = take(s, pp); s->hr = take(s, pp); s->hlbx = take(s, pp);
    s->hubx = take(s, pp); s->hlbu = take(s, pp); s->hubu = take(s, pp); s->hC = take(s, pp);
    s->hD = take(s, pp); s->hlg = take(s, pp); s->hug = take(s, pp);
    s->hidxbx = take(s, n1 * sizeof(int *)); s->hidxbu = take(s, n1 * sizeof(int *));
    if (!s->hidxbu) { hil_qp_free(s); return NULL; }
    for (int k = 0; k < n1; ++k) {
        s->hQ[k] = s->Q + k * nx * nx; s->hS[k] = s->S + k * nu * nx; s->hR[k] = s->R + k * nu * nu;
        s->hlbx[k] = s->lbx + k * nx; s->hubx[k] = s->ubx + k * nx;
        s->hidxbx[k] = k == 0 ? s->idxbx0 : s->idxbx_mid;
        s->hidxbu[k] = s->idxbu;
    }
    if (s->nsg) {   /* soft rows: cost and slack bounds per stage, constraint bounds copied */
        int m = s->nsg;
        size_t sv = (n1 * m + 1) * sizeof(double);
        s->Zl = take(s, sv); s->Zu = take(s, sv); s->zl = take(s, sv); s->zu = take(s, sv);
        s->ls0 = take(s, sv);
        s->slv = take(s, (m + 1) * sizeof(double)); s->suv = take(s, (m + 1) * sizeof(double));   /* one stage */
        s->lgc = take(s, (N * ng + 1) * sizeof(double)); s->ugc = take(s, (N * ng + 1) * sizeof(double));
        s->hZl = take(s, pp); s->hZu = take(s, pp); s->hzl = take(s, pp); s->hzu = take(s, pp);
        s->hls = take(s, pp);
        int nc_max = nu + nx + ng;   /* constraints of a stage: its boxes and general rows */
        s->hidxs = take(s, n1 * sizeof(int *)); s->hidxs_rev = take(s, n1 * sizeof(int *));
        int *idxs = take(s, n1 * (m + 1) * sizeof(int)), *idxs_rev = take(s, n1 * (nc_max + 1) * sizeof(int));
        if (!idxs_rev) { hil_qp_free(s); return NULL; }
        for (int k = 0; k < n1; ++k) {
            int nb = s->nbu_v[k] + s->nbx_v[k], nc = nb + s->ng_v[k];
            s->hZl[k] = s->Zl + k * m; s->hZu[k] = s->Zu + k * m; s->hzl[k] = s->zl + k * m;
            s->hzu[k] = s->zu + k * m; s->hls[k] = s->ls0 + k * m;
            s->hidxs[k] = idxs + k * (m + 1);
            s->hidxs_rev[k] = idxs_rev + k * (nc_max + 1);
            for (int i = 0; i < nc; ++i) s->hidxs_rev[k][i] = -1;
            if (k < N) for (int j = 0; j < m; ++j) {
                s->hidxs[k][j] = nb + s->soft_list[j];
                s->hidxs_rev[k][nb + s->soft_list[j]] = j;
            }
        }
    }
    return s;
}

void hil_qp_bind(hil_qp *s, const double *Hs, const double *HN, const double *gs, const double *gN,
                 const double *Gs, const double *gaps, const double *Cs, const double *lcs,
                 const double *ucs, const double *lbs, const double *ubs, const double *lbN,
                 const double *ubN, double *dw, double *info) {
    int N = s->N, nx = s->nx, nu = s->nu, ng = s->ng, nz = nx + nu;
    s->Hs = Hs; s->HN = HN; s->gs = gs; s->gN = gN; s->Gs = Gs; s->gaps = gaps; s->Cs = Cs;
    s->lcs = lcs; s->ucs = ucs; s->lbs = lbs; s->ubs = ubs; s->lbN = lbN; s->ubN = ubN;
    s->dw = dw; s->info = info;
    for (int k = 0; k < N; ++k) {   /* blocks used in place */
        s->hA[k] = (double *)Gs + k * nx * nz;
        s->hB[k] = (double *)Gs + k * nx * nz + nx * nx;
        s->hb[k] = (double *)gaps + k * nx;
        s->hq[k] = (double *)gs + k * nz;
        s->hr[k] = (double *)gs + k * nz + nx;
        s->hlbu[k] = (double *)lbs + k * nz + nx;
        s->hubu[k] = (double *)ubs + k * nz + nx;
        if (s->Cq) {   /* merged rows: compact copies, written per tick */
            s->hC[k] = s->Cq + k * s->ngq * (nx + s->nu_q);
            s->hD[k] = s->hC[k] + s->ngq * nx;
        } else {
            s->hC[k] = (double *)Cs + k * ng * nz;
            s->hD[k] = (double *)Cs + k * ng * nz + ng * nx;
        }
        s->hlg[k] = (double *)lcs + k * ng;
        s->hug[k] = (double *)ucs + k * ng;
    }
    s->hq[N] = (double *)gN;
    if (s->elim) { s->hb[0] = s->b0; s->hr[0] = s->r0; s->hlg[0] = s->lg0; s->hug[0] = s->ug0; }
    if (s->nsg) for (int k = 0; k < N; ++k) { s->hlg[k] = s->lgc + k * s->ngq; s->hug[k] = s->ugc + k * s->ngq; }
}

/* The soft rows' bounds and costs from the stage data (see the header comment); after x0 elimination. */
static void soft_data(hil_qp *s) {
    int N = s->N, nx = s->nx, nu = s->nu, ng = s->ng, nz = nx + nu, m = s->nsg, ngq = s->ngq;
    for (int k = 0; k < N; ++k) {
        const double *lc = (k == 0 && s->elim) ? s->lg0 : s->lcs + k * ng;
        const double *uc = (k == 0 && s->elim) ? s->ug0 : s->ucs + k * ng;
        double *lg = s->lgc + k * ngq, *ug = s->ugc + k * ngq;
        for (int q = 0; q < ngq; ++q) { lg[q] = lc[s->q_row[q]]; ug[q] = uc[s->q_row[q]]; }
        const double *C = s->Cs + k * ng * nz, *H = s->Hs + k * nz * nz, *g = s->gs + k * nz;
        const double *lb = s->lbs + k * nz;
        for (int j = 0; j < m; ++j) {
            int q = s->soft_list[j], i = s->q_row[q], p = s->q_partner[q], v = nx + s->nu_q + s->soft_row[i];
            double c = C[i + v * ng], a = fabs(c), shift = c * lb[v];
            lg[q] -= shift; ug[q] -= shift;
            double Z = H[v + v * nz] / (c * c), z = (H[v + v * nz] * lb[v] + g[v]) / a;
            int lower = c > 0, upper = c < 0;
            if (p >= 0) {   /* the merged row: the tighter bound on each side */
                double cp = C[p + v * ng], sp = cp * lb[v], l = lc[p] - sp, u = uc[p] - sp;
                if (l > lg[q]) lg[q] = l;
                if (u < ug[q]) ug[q] = u;
                lower |= cp > 0; upper |= cp < 0;
            }
            s->hZl[k][j] = Z; s->hZu[k][j] = Z;
            s->hzl[k][j] = lower ? z : 0.0;
            s->hzu[k][j] = upper ? z : 0.0;
        }
    }
}

/* du of the slack inputs at stage k from HPIPM's slacks: lb_s + the largest relaxation over |c|. */
static void soft_step(hil_qp *s, int k, double *z) {
    int nx = s->nx, nu = s->nu, ng = s->ng, nz = nx + nu;
    const double *C = s->Cs + k * ng * nz, *lb = s->lbs + k * nz;
    d_ocp_qp_sol_get_sl(k, &s->sol, s->slv);
    d_ocp_qp_sol_get_su(k, &s->sol, s->suv);
    for (int q = 0; q < s->ns_u; ++q) z[nx + s->nu_q + q] = 0.0;
    for (int r = 0; r < s->n_srow; ++r) {
        int i = s->srow[r], j = s->srow_j[r], v = nx + s->nu_q + s->soft_row[i];
        double c = C[i + v * ng], t = (c > 0 ? s->slv[j] : s->suv[j]) / fabs(c);
        if (t > z[v]) z[v] = t;
    }
    for (int q = 0; q < s->ns_u; ++q) z[nx + s->nu_q + q] += lb[nx + s->nu_q + q];
}

/* Copy the non-contiguous blocks (and fold dx0 into stage 0), solve, write dw and info.
 * Returns HPIPM's status (0 success, 1 max iterations, 2 minimum step, 3 NaN). */
int hil_qp_solve(hil_qp *s) {
    int N = s->N, nx = s->nx, nu = s->nu, ng = s->ng, nz = nx + nu, nb = s->nbx_mid, nq = s->nu_q;
    const double *dx0 = s->lbs;     /* stage 0's state bounds: lb = ub = dx0 */
    for (int k = 0; k < N; ++k) {
        const double *H = s->Hs + k * nz * nz;
        double *Q = s->hQ[k], *S = s->hS[k], *R = s->hR[k];
        for (int j = 0; j < nx; ++j) {
            for (int i = 0; i < nx; ++i) Q[i + j * nx] = H[i + j * nz];
            for (int i = 0; i < nq; ++i) S[i + j * nq] = H[nx + i + j * nz];
        }
        for (int j = 0; j < nq; ++j)
            for (int i = 0; i < nq; ++i) R[i + j * nq] = H[nx + i + (nx + j) * nz];
        const double *lb = s->lbs + k * nz, *ub = s->ubs + k * nz;
        if (k == 0) {
            memcpy(s->hlbx[0], lb, nx * sizeof(double));
            memcpy(s->hubx[0], ub, nx * sizeof(double));
        } else {
            for (int i = 0; i < nb; ++i) {
                s->hlbx[k][i] = lb[s->idxbx_mid[i]];
                s->hubx[k][i] = ub[s->idxbx_mid[i]];
            }
        }
    }
    memcpy(s->hQ[N], s->HN, nx * nx * sizeof(double));
    for (int i = 0; i < nb; ++i) {
        s->hlbx[N][i] = s->lbN[s->idxbx_mid[i]];
        s->hubx[N][i] = s->ubN[s->idxbx_mid[i]];
    }
    if (s->elim) {   /* b0 = gap0 + A0 dx0, r0 = r0 + S0 dx0, g0 bounds - C0 dx0 */
        const double *A0 = s->Gs, *S0 = s->hS[0], *C0 = s->Cs, *r = s->gs + nx;
        for (int i = 0; i < nx; ++i) s->b0[i] = s->gaps[i];
        for (int i = 0; i < nq; ++i) s->r0[i] = r[i];
        for (int i = 0; i < ng; ++i) { s->lg0[i] = s->lcs[i]; s->ug0[i] = s->ucs[i]; }
        for (int j = 0; j < nx; ++j) {
            double d = dx0[j];
            for (int i = 0; i < nx; ++i) s->b0[i] += A0[i + j * nx] * d;
            for (int i = 0; i < nq; ++i) s->r0[i] += S0[i + j * nq] * d;
            for (int i = 0; i < ng; ++i) { double c = C0[i + j * ng] * d; s->lg0[i] -= c; s->ug0[i] -= c; }
        }
    }
    if (s->nsg) soft_data(s);
    if (s->Cq) {   /* merged rows: HPIPM's [C D] rows of each stage, compact */
        int ngq = s->ngq, nc = nx + nq;
        for (int k = 0; k < N; ++k) {
            const double *C = s->Cs + k * ng * nz;
            double *Cq = s->Cq + k * ngq * nc;
            for (int j = 0; j < nc; ++j)
                for (int q = 0; q < ngq; ++q) Cq[q + j * ngq] = C[s->q_row[q] + j * ng];
        }
    }
    d_ocp_qp_set_all(s->hA, s->hB, s->hb, s->hQ, s->hS, s->hR, s->hq, s->hr, s->hidxbx, s->hlbx,
                     s->hubx, s->hidxbu, s->hlbu, s->hubu, s->hC, s->hD, s->hlg, s->hug, s->hZl, s->hZu,
#ifdef HIL_HPIPM_UPSTREAM
                     s->hzl, s->hzu, s->hidxs, s->hls, s->hls, &s->qp);
#else
                     s->hzl, s->hzu, s->hidxs, s->hidxs_rev, s->hls, s->hls, &s->qp);
#endif
    int status = 0, iter = 0;
    double res_stat = 0, res_comp = 0;
    if (s->cond == 2) {
        d_cond_qp_cond(&s->qp, &s->dqp, &s->c_arg, &s->c_ws);
        d_dense_qp_ipm_solve(&s->dqp, &s->dsol, &s->darg, &s->dws);
        d_cond_qp_expand_sol(&s->qp, &s->dsol, &s->sol, &s->c_arg, &s->c_ws);
        d_dense_qp_ipm_get_status(&s->dws, &status);
        d_dense_qp_ipm_get_iter(&s->dws, &iter);
        d_dense_qp_ipm_get_max_res_stat(&s->dws, &res_stat);
        d_dense_qp_ipm_get_max_res_comp(&s->dws, &res_comp);
    } else {
        if (s->cond == 1) {
            d_part_cond_qp_cond(&s->qp, &s->qp2, &s->pc_arg, &s->pc_ws);
            d_ocp_qp_ipm_solve(&s->qp2, &s->sol2, &s->arg, &s->ws);
#ifdef HIL_HPIPM_UPSTREAM
            d_part_cond_qp_expand_sol(&s->qp, &s->qp2, &s->sol2, &s->sol, &s->pc_arg, &s->pc_ws);
#else
            d_part_cond_qp_expand_sol(&s->qp, &s->sol2, &s->sol, &s->pc_arg, &s->pc_ws);
#endif
        } else {
            d_ocp_qp_ipm_solve(&s->qp, &s->sol, &s->arg, &s->ws);
        }
        d_ocp_qp_ipm_get_status(&s->ws, &status);
        d_ocp_qp_ipm_get_iter(&s->ws, &iter);
        d_ocp_qp_ipm_get_max_res_stat(&s->ws, &res_stat);
        d_ocp_qp_ipm_get_max_res_comp(&s->ws, &res_comp);
    }
    double *dw = s->dw;
    for (int k = 0; k <= N; ++k) {
        if (k == 0 && s->elim) memcpy(dw, dx0, nx * sizeof(double));
        else d_ocp_qp_sol_get_x(k, &s->sol, dw + k * nz);
        if (k < N) d_ocp_qp_sol_get_u(k, &s->sol, dw + k * nz + nx);
        if (k < N && s->nsg) soft_step(s, k, dw + k * nz);
    }
    /* max violation of the QP's own constraints by dw (NaN propagates as +inf) */
    double viol = 0.0;
#define VIOL(v) do { double v_ = (v); if (!(v_ <= viol)) viol = isnan(v_) ? INFINITY : v_; } while (0)
    for (int k = 0; k < N; ++k) {
        const double *z = dw + k * nz, *zn = dw + (k + 1) * nz;
        const double *G = s->Gs + k * nx * nz, *C = s->Cs + k * ng * nz;
        for (int i = 0; i < nx; ++i) {
            double r = s->gaps[k * nx + i] - zn[i];
            for (int j = 0; j < nz; ++j) r += G[i + j * nx] * z[j];
            VIOL(fabs(r));
        }
        for (int i = 0; i < ng; ++i) {
            double c = 0.0;
            for (int j = 0; j < nz; ++j) c += C[i + j * ng] * z[j];
            VIOL(s->lcs[k * ng + i] - c);
            VIOL(c - s->ucs[k * ng + i]);
        }
        const double *lb = s->lbs + k * nz, *ub = s->ubs + k * nz;
        for (int j = k == 0 ? 0 : nx; j < nz; ++j) { VIOL(lb[j] - z[j]); VIOL(z[j] - ub[j]); }
        if (k > 0) for (int i = 0; i < nb; ++i) {
            int j = s->idxbx_mid[i];
            VIOL(lb[j] - z[j]); VIOL(z[j] - ub[j]);
        }
    }
    for (int i = 0; i < nb; ++i) {
        int j = s->idxbx_mid[i];
        VIOL(s->lbN[j] - dw[N * nz + j]); VIOL(dw[N * nz + j] - s->ubN[j]);
    }
#undef VIOL
    s->info[0] = status; s->info[1] = iter; s->info[2] = viol;
    s->info[3] = res_stat; s->info[4] = res_comp;
    return status;
}

/* Register the compiled model function (casadi codegen: fun + its _work sizes), its n_in input
 * and n_out output pointers, the trajectories X (nx, N+1) and U (nu, N) the step is applied to,
 * their scales and the accepted violation. Returns 0, or -1 if out of memory. */
/* c: fun with its work arrays (sizes from casadi's _work function), its n_in inputs and n_out outputs. */
static int bind_call(hil_qp *s, cs_call *c, cs_fun fun, cs_work work, int n_in, const double **ins, int n_out,
                     double **outs) {
    cs_int sz_arg = n_in, sz_res = n_out, sz_iw = 0, sz_w = 0;
    if (work && work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return -1;
    if (sz_arg < n_in) sz_arg = n_in;
    if (sz_res < n_out) sz_res = n_out;
    c->arg = take(s, sz_arg * sizeof(double *));
    c->res = take(s, sz_res * sizeof(double *));
    c->iw = take(s, (sz_iw + 1) * sizeof(cs_int));
    c->w = take(s, (sz_w + 1) * sizeof(double));
    if (!c->w) return -1;
    for (int i = 0; i < n_in; ++i) c->arg[i] = ins[i];
    for (int i = 0; i < n_out; ++i) c->res[i] = outs[i];
    c->fun = fun;
    return 0;
}

static int call(const cs_call *c) { return c->fun(c->arg, c->res, c->iw, c->w, 0); }

int hil_qp_bind_model(hil_qp *s, cs_fun fun, cs_work work, int n_in, const double **ins, int n_out,
                      double **outs, double *X, double *U, const double *sx, const double *su,
                      double feas_tol) {
    if (bind_call(s, &s->model, fun, work, n_in, ins, n_out, outs)) return -1;
    s->X = X; s->U = U; s->sx = sx; s->su = su; s->feas_tol = feas_tol;
    return 0;
}

/* Register a compiled casadi function run at the start of each tick (a state predictor: the controller's
 * delay compensation): its n_in inputs and its one output x_pred (nx); the tick then sets the model's initial
 * state x0 (nx, one of the model function's inputs) to x_pred clipped to [x_lo, x_hi] (as Python's
 * min(max(v, lo), hi); -inf/inf: not clipped) when every x_pred is finite, else to x_meas. Returns 0, or -1
 * if out of memory. */
int hil_qp_bind_pre(hil_qp *s, cs_fun fun, cs_work work, int n_in, const double **ins, double *x_pred,
                    double *x0, const double *x_meas, const double *x_lo, const double *x_hi) {
    if (bind_call(s, &s->pre, fun, work, n_in, ins, 1, &x_pred)) return -1;
    s->x_pred = x_pred; s->x0 = x0; s->x_meas = x_meas; s->x_lo = x_lo; s->x_hi = x_hi;
    return 0;
}

/* Register the stage inputs run first in each tick: a compiled casadi function (fun, or NULL for none) of
 * n_in inputs into n_out outputs, then n_copy strided copies, copy i: count[i] elements from src[i] (stride
 * sstride[i], 0 broadcasts one value) to dst[i] (stride dstride[i]), op[i] 0: dst = src, 1: dst = min(dst, src)
 * (NaN in either gives NaN, as numpy.minimum). Strides in doubles. Returns 0, or -1 if out of memory. */
int hil_qp_bind_inputs(hil_qp *s, cs_fun fun, cs_work work, int n_in, const double **ins, int n_out, double **outs,
                       int n_copy, const double **src, const int *sstride, double **dst, const int *dstride,
                       const int *count, const int *op) {
    if (fun && bind_call(s, &s->inputs, fun, work, n_in, ins, n_out, outs)) return -1;
    s->cp_src = take(s, (n_copy + 1) * sizeof(double *));
    s->cp_dst = take(s, (n_copy + 1) * sizeof(double *));
    s->cp_sstride = take(s, (n_copy + 1) * sizeof(int));
    s->cp_dstride = take(s, (n_copy + 1) * sizeof(int));
    s->cp_n = take(s, (n_copy + 1) * sizeof(int));
    s->cp_op = take(s, (n_copy + 1) * sizeof(int));
    if (!s->cp_op) return -1;
    for (int i = 0; i < n_copy; ++i) {
        s->cp_src[i] = src[i]; s->cp_dst[i] = dst[i]; s->cp_sstride[i] = sstride[i];
        s->cp_dstride[i] = dstride[i]; s->cp_n[i] = count[i]; s->cp_op[i] = op[i];
    }
    s->n_copy = n_copy;
    return 0;
}

/* The stage inputs of hil_qp_bind_inputs; 0, or 3 if the function reported an error. */
static int stage_inputs(hil_qp *s) {
    if (s->inputs.fun && call(&s->inputs)) return 3;
    for (int i = 0; i < s->n_copy; ++i) {
        const double *a = s->cp_src[i];
        double *d = s->cp_dst[i];
        int sa = s->cp_sstride[i], sd = s->cp_dstride[i], n = s->cp_n[i];
        if (s->cp_op[i] == 0) {
            for (int k = 0; k < n; ++k) d[k * sd] = a[k * sa];
        } else {
            for (int k = 0; k < n; ++k) {
                double v = a[k * sa], *t = d + k * sd;
                if (v < *t || v != v) *t = v;
            }
        }
    }
    return 0;
}

/* Move the warm start forward by key = dt / T_s shooting intervals (key >= 0), in place: node i of X
 * becomes X linearly interpolated at time i + key (clipped to node N), U piecewise constant (the
 * interval holding i + key, the last one held); rti.RTISolver.shift documents the same map. Forward
 * in i, every read is at a node >= i, so nothing is overwritten before it is read. */
void hil_qp_shift(hil_qp *s, double key) {
    int N = s->N, nx = s->nx, nu = s->nu;
    double *X = s->X, *U = s->U;
    for (int i = 0; i <= N; ++i) {
        double pos = i + key;
        if (pos > N) pos = N;
        int i0 = (int)floor(pos + 1e-9);
        if (i0 > N) i0 = N;
        int i1 = i0 + 1 > N ? N : i0 + 1;
        double w = pos - i0;
        for (int r = 0; r < nx; ++r) X[r + i * nx] = X[r + i0 * nx] * (1.0 - w) + X[r + i1 * nx] * w;
        if (i < N) {
            int j = i0 > N - 1 ? N - 1 : i0;
            if (j != i) for (int r = 0; r < nu; ++r) U[r + i * nu] = U[r + j * nu];
        }
    }
}

static int all_finite(const double *a, int n) {
    double t = 0.0;
    for (int i = 0; i < n; ++i) t += a[i] * 0.0;   /* 0 for finite, NaN for NaN or inf */
    return t == 0.0;
}

/* One RTI: the stage inputs where bound (hil_qp_bind_inputs), the state predictor where one is bound
 * (hil_qp_bind_pre), evaluate the model (linearisations,
 * gaps, bounds), solve, apply the step to X and U.
 * Returns 0 step applied; 1 the QP failed (status, violation or non-finite step; X, U kept);
 * 2 the linearisation is not finite (no QP run); 3 the model function (or the predictor) reported an error.
 * ``inject``: a test hook, NaN in stage 0's input gradient (used with or without x0 elimination)
 * after the model check. */
/* The predictor of hil_qp_bind_pre into x0; 0, or 3 if it reported an error. */
static int predict_x0(hil_qp *s) {
    int nx = s->nx;
    if (call(&s->pre)) return 3;
    if (!all_finite(s->x_pred, nx)) {
        for (int i = 0; i < nx; ++i) s->x0[i] = s->x_meas[i];
        return 0;
    }
    for (int i = 0; i < nx; ++i) {
        double v = s->x_pred[i];
        double m = s->x_lo[i] > v ? s->x_lo[i] : v;       /* Python's max(v, lo), then min(m, hi) */
        s->x0[i] = s->x_hi[i] < m ? s->x_hi[i] : m;
    }
    return 0;
}

int hil_qp_tick(hil_qp *s, int inject) {
    int N = s->N, nx = s->nx, nu = s->nu, nz = nx + nu;
    if ((s->n_copy || s->inputs.fun) && stage_inputs(s)) { s->info[1] = 0; s->info[2] = NAN; return 3; }
    if ((s->pre.fun && predict_x0(s)) || call(&s->model)) { s->info[1] = 0; s->info[2] = NAN; return 3; }
    if (!all_finite(s->gaps, nx * N) || !all_finite(s->gs, nz * N) || !all_finite(s->Gs, nx * nz * N)) {
        s->info[1] = 0; s->info[2] = NAN;
        return 2;
    }
    if (inject) ((double *)s->gs)[nx] = NAN;
    hil_qp_solve(s);
    double *dw = s->dw;
    if (!(s->info[2] < s->feas_tol) || !all_finite(dw, N * nz + nx)) return 1;
    for (int k = 0; k <= N; ++k) {
        const double *d = dw + k * nz;
        double *x = s->X + k * nx;
        for (int i = 0; i < nx; ++i) x[i] += s->sx[i] * d[i];
        if (k < N) {
            double *u = s->U + k * nu;
            for (int i = 0; i < nu; ++i) u[i] += s->su[i] * d[nx + i];
        }
    }
    return 0;
}
