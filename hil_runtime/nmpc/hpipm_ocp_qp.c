/* Direct binding of HPIPM's OCP QP interior-point solver for the RTI engine (rti.py).
 *
 * Why by hand: casadi's conic("hpipm") re-creates HPIPM's dimensions, QP, solution, argument
 * and workspace (malloc + create) on every call and converts the sparse QP to stage blocks,
 * which costs ~150 us per tick on the traction OCP (N = 10) while HPIPM's iterations take
 * ~20 us; casadi's code generation of that conic fails on the second call (min-step status
 * from stale workspace) in casadi 3.8.2. This file creates everything once and per tick only
 * copies the stage blocks (already laid out per stage by the fused casadi function) into
 * HPIPM and runs its IPM. The HPIPM and BLASFEO libraries and headers are the ones shipped in
 * the casadi wheel.
 *
 * Stage data (column-major, the layout of rti.build_stage_function's outputs), nz = nx + nu:
 *   Hs  nz x nz*N   [Q S'; S R] per stage        HN  nx x nx
 *   gs  nz x N      [q; r]                       gN  nx
 *   Gs  nx x nz*N   [A B]                        gaps nx x N   (b_k: dx+ = A dx + B du + b)
 *   Cs  ng x nz*N   [C D]                        lcs, ucs ng x N
 *   lbs, ubs nz x N [x bounds; u bounds]         lbN, ubN nx
 * Stage 0 bounds all nx states (lbx = ubx: the measured initial state); stages 1..N bound the
 * states listed in idxbx (may be none); every stage bounds all nu inputs.
 * Output dw = [dx_0 du_0 ... dx_{N-1} du_{N-1} dx_N] and info = [status, iterations,
 * max constraint violation of dw (dynamics, general and box constraints), res_stat, res_comp].
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp_ipm.h"
#include "hpipm_d_ocp_qp_sol.h"

typedef struct {
    int N, nx, nu, ng, nbx_mid;
    int *nx_v, *nu_v, *nbx_v, *nbu_v, *ng_v, *ns_v;
    int *idxbx0, *idxbx_mid, *idxbu;
    void *dim_mem, *qp_mem, *sol_mem, *arg_mem, *ws_mem;
    struct d_ocp_qp_dim dim;
    struct d_ocp_qp qp;
    struct d_ocp_qp_sol sol;
    struct d_ocp_qp_ipm_arg arg;
    struct d_ocp_qp_ipm_ws ws;
    double *Q, *S, *R, *lbx, *ubx;          /* per-stage copies (non-contiguous in the input) */
    double **hA, **hB, **hb, **hQ, **hS, **hR, **hq, **hr, **hlbx, **hubx, **hlbu, **hubu;
    double **hC, **hD, **hlg, **hug;
    int **hidxbx, **hidxbu;
    /* bound data: pointers registered once by hil_qp_bind */
    const double *Hs, *HN, *gs, *gN, *Gs, *gaps, *Cs, *lcs, *ucs, *lbs, *ubs, *lbN, *ubN;
    double *dw, *info;
} hil_qp;

static void *zalloc(size_t n) { void *p = calloc(1, n ? n : 1); return p; }

void hil_qp_free(hil_qp *s) {
    if (!s) return;
    void *ptrs[] = {s->nx_v, s->nu_v, s->nbx_v, s->nbu_v, s->ng_v, s->ns_v, s->idxbx0, s->idxbx_mid,
                    s->idxbu, s->dim_mem, s->qp_mem, s->sol_mem, s->arg_mem, s->ws_mem, s->Q, s->S, s->R,
                    s->lbx, s->ubx, s->hA, s->hB, s->hb, s->hQ, s->hS, s->hR, s->hq, s->hr, s->hlbx,
                    s->hubx, s->hlbu, s->hubu, s->hC, s->hD, s->hlg, s->hug, s->hidxbx, s->hidxbu};
    for (size_t i = 0; i < sizeof(ptrs) / sizeof(ptrs[0]); ++i) free(ptrs[i]);
    free(s);
}

/* mode: 0 speed_abs, 1 speed, 2 balance, 3 robust (HPIPM's defaults for that mode), then
 * n_opt options by HPIPM's argument names (d_ocp_qp_ipm_arg_set), integer ones where is_int. */
hil_qp *hil_qp_create(int N, int nx, int nu, int ng, int nbx_mid, const int *idxbx_mid, int mode,
                      int n_opt, char **opt_names, const double *opt_values, const int *opt_is_int) {
    hil_qp *s = zalloc(sizeof(hil_qp));
    if (!s) return NULL;
    int n1 = N + 1, nz = nx + nu;
    s->N = N; s->nx = nx; s->nu = nu; s->ng = ng; s->nbx_mid = nbx_mid;
    s->nx_v = zalloc(n1 * sizeof(int)); s->nu_v = zalloc(n1 * sizeof(int));
    s->nbx_v = zalloc(n1 * sizeof(int)); s->nbu_v = zalloc(n1 * sizeof(int));
    s->ng_v = zalloc(n1 * sizeof(int)); s->ns_v = zalloc(n1 * sizeof(int));
    s->idxbx0 = zalloc(nx * sizeof(int)); s->idxbx_mid = zalloc((nbx_mid + 1) * sizeof(int));
    s->idxbu = zalloc(nu * sizeof(int));
    for (int i = 0; i < nx; ++i) s->idxbx0[i] = i;
    for (int i = 0; i < nbx_mid; ++i) s->idxbx_mid[i] = idxbx_mid[i];
    for (int i = 0; i < nu; ++i) s->idxbu[i] = i;
    for (int k = 0; k < n1; ++k) {
        s->nx_v[k] = nx;
        s->nu_v[k] = k < N ? nu : 0;
        s->nbx_v[k] = k == 0 ? nx : nbx_mid;
        s->nbu_v[k] = k < N ? nu : 0;
        s->ng_v[k] = k < N ? ng : 0;
    }
    s->dim_mem = zalloc(d_ocp_qp_dim_memsize(N));
    d_ocp_qp_dim_create(N, &s->dim, s->dim_mem);
    d_ocp_qp_dim_set_all(s->nx_v, s->nu_v, s->nbx_v, s->nbu_v, s->ng_v, s->ns_v, &s->dim);
    s->qp_mem = zalloc(d_ocp_qp_memsize(&s->dim));
    d_ocp_qp_create(&s->dim, &s->qp, s->qp_mem);
    s->sol_mem = zalloc(d_ocp_qp_sol_memsize(&s->dim));
    d_ocp_qp_sol_create(&s->dim, &s->sol, s->sol_mem);
    s->arg_mem = zalloc(d_ocp_qp_ipm_arg_memsize(&s->dim));
    d_ocp_qp_ipm_arg_create(&s->dim, &s->arg, s->arg_mem);
    d_ocp_qp_ipm_arg_set_default((enum hpipm_mode)mode, &s->arg);
    for (int i = 0; i < n_opt; ++i) {
        if (opt_is_int[i]) {
            int v = (int)opt_values[i];
            d_ocp_qp_ipm_arg_set(opt_names[i], &v, &s->arg);
        } else {
            double v = opt_values[i];
            d_ocp_qp_ipm_arg_set(opt_names[i], &v, &s->arg);
        }
    }
    s->ws_mem = zalloc(d_ocp_qp_ipm_ws_memsize(&s->dim, &s->arg));
    d_ocp_qp_ipm_ws_create(&s->dim, &s->arg, &s->ws, s->ws_mem);

    s->Q = zalloc(n1 * nx * nx * sizeof(double));
    s->S = zalloc(n1 * nu * nx * sizeof(double) + sizeof(double));
    s->R = zalloc(n1 * nu * nu * sizeof(double) + sizeof(double));
    s->lbx = zalloc(n1 * nx * sizeof(double)); s->ubx = zalloc(n1 * nx * sizeof(double));
    size_t pp = n1 * sizeof(double *);
    s->hA = zalloc(pp); s->hB = zalloc(pp); s->hb = zalloc(pp); s->hQ = zalloc(pp); s->hS = zalloc(pp);
    s->hR = zalloc(pp); s->hq = zalloc(pp); s->hr = zalloc(pp); s->hlbx = zalloc(pp);
    s->hubx = zalloc(pp); s->hlbu = zalloc(pp); s->hubu = zalloc(pp); s->hC = zalloc(pp);
    s->hD = zalloc(pp); s->hlg = zalloc(pp); s->hug = zalloc(pp);
    s->hidxbx = zalloc(n1 * sizeof(int *)); s->hidxbu = zalloc(n1 * sizeof(int *));
    if (!s->ws_mem || !s->hidxbu) { hil_qp_free(s); return NULL; }
    for (int k = 0; k < n1; ++k) {
        s->hQ[k] = s->Q + k * nx * nx; s->hS[k] = s->S + k * nu * nx; s->hR[k] = s->R + k * nu * nu;
        s->hlbx[k] = s->lbx + k * nx; s->hubx[k] = s->ubx + k * nx;
        s->hidxbx[k] = k == 0 ? s->idxbx0 : s->idxbx_mid;
        s->hidxbu[k] = s->idxbu;
    }
    (void)nz;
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
        s->hC[k] = (double *)Cs + k * ng * nz;
        s->hD[k] = (double *)Cs + k * ng * nz + ng * nx;
        s->hlg[k] = (double *)lcs + k * ng;
        s->hug[k] = (double *)ucs + k * ng;
    }
    s->hq[N] = (double *)gN;
}

/* Copy the non-contiguous blocks, solve, write dw and info. Returns HPIPM's status
 * (0 success, 1 max iterations, 2 minimum step, 3 NaN). */
int hil_qp_solve(hil_qp *s) {
    int N = s->N, nx = s->nx, nu = s->nu, ng = s->ng, nz = nx + nu, nb = s->nbx_mid;
    for (int k = 0; k < N; ++k) {
        const double *H = s->Hs + k * nz * nz;
        double *Q = s->hQ[k], *S = s->hS[k], *R = s->hR[k];
        for (int j = 0; j < nx; ++j) {
            for (int i = 0; i < nx; ++i) Q[i + j * nx] = H[i + j * nz];
            for (int i = 0; i < nu; ++i) S[i + j * nu] = H[nx + i + j * nz];
        }
        for (int j = 0; j < nu; ++j)
            for (int i = 0; i < nu; ++i) R[i + j * nu] = H[nx + i + (nx + j) * nz];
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
    d_ocp_qp_set_all(s->hA, s->hB, s->hb, s->hQ, s->hS, s->hR, s->hq, s->hr, s->hidxbx, s->hlbx,
                     s->hubx, s->hidxbu, s->hlbu, s->hubu, s->hC, s->hD, s->hlg, s->hug, NULL, NULL,
                     NULL, NULL, NULL, NULL, NULL, NULL, &s->qp);
    d_ocp_qp_ipm_solve(&s->qp, &s->sol, &s->arg, &s->ws);
    int status = 0, iter = 0;
    double res_stat = 0, res_comp = 0;
    d_ocp_qp_ipm_get_status(&s->ws, &status);
    d_ocp_qp_ipm_get_iter(&s->ws, &iter);
    d_ocp_qp_ipm_get_max_res_stat(&s->ws, &res_stat);
    d_ocp_qp_ipm_get_max_res_comp(&s->ws, &res_comp);
    double *dw = s->dw;
    for (int k = 0; k <= N; ++k) {
        d_ocp_qp_sol_get_x(k, &s->sol, dw + k * nz);
        if (k < N) d_ocp_qp_sol_get_u(k, &s->sol, dw + k * nz + nx);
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
