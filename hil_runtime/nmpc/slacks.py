"""Slack inputs that HPIPM can take as soft constraints instead (the direct binding's ``qp_soft_slacks``).

The OCPs write a soft constraint as the paper does: a slack input eps >= 0, a residual entry
w eps^2 and the slack added to the constraint, h = g(x, u) +- eps. An input is such a pure slack
when it is one of the trailing inputs and (checked on the casadi expressions):
- the dynamics do not depend on it;
- exactly one residual row depends on it, and that row is c eps (nothing else in it);
- every path-constraint row that depends on it is linear in it with a constant coefficient, and
  depends on no other slack;
- its default bounds are lbu = 0 < ubu.
Then the QP's solution is the same with the slack removed from the inputs and each of its rows
made an HPIPM soft constraint on the side the slack relaxes (quadratic cost H_ss / c^2, linear
cost from its gradient; ``hpipm_ocp_qp.c``): fewer inputs per stage for the Riccati recursion. The
slack's value is recovered from HPIPM's, so X, U and everything recorded from them are unchanged.
The slack's upper bound is not a constraint of that QP (the OCPs make it loose by design); the
binding's violation check of the recovered step still applies it.
Two rows of one slack that relax opposite sides of the same expression (g - eps <= a and
g + eps >= b, the coefficients +-c) become one HPIPM row b <= g <= a, soft on both sides (``merged_into``):
each side already had a slack of its own in HPIPM's form, so the solution is the same with one general
constraint fewer per stage (the rows' other sides, which the OCPs leave loose, give way to the tighter
bounds of the pair: the intersection of both rows).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .ocp import OCP


@dataclass(frozen=True)
class SoftSlacks:
    """The trailing ``n`` inputs are pure slacks; ``slack_of_row[i]``: the slack (0..n-1, counted
    from the first of them) that path-constraint row i contains, -1 for a hard row; ``merged_into[i]``: the
    earlier row that row i is merged into (one HPIPM row, see the module docstring), -1 for none (empty: none)."""
    n: int
    slack_of_row: tuple[int, ...]
    merged_into: tuple[int, ...] = ()

    @property
    def soft_rows(self) -> int:
        return sum(1 for s in self.slack_of_row if s >= 0)


def _is_pure_slack(ocp: OCP, j: int, others: list[int]) -> list[int] | None:
    """The h rows of input j if it is a pure slack (see the module docstring), else None."""
    m = ocp.model
    uj = m.u[j]
    d = ocp.defaults()
    if not (d["lbu"][j] == 0.0 and d["ubu"][j] > 0.0):
        return None
    if ca.depends_on(m.f, uj):
        return None
    rest = ca.vertcat(m.x, m.p, *[m.u[i] for i in range(m.nu) if i != j])
    r = ocp.residual
    rows = [k for k in range(r.numel()) if ca.depends_on(r[k], uj)]
    if len(rows) != 1 or ca.depends_on(r[rows[0]], rest) or not ca.is_linear(r[rows[0]], uj):
        return None
    if ocp.residual_e is not None and ca.depends_on(ocp.residual_e, uj):
        return None
    h_rows = []
    for i in range(ocp.nh):
        hi = ocp.h[i]
        if not ca.depends_on(hi, uj):
            continue
        if not ca.is_linear(hi, uj) or not ca.simplify(ca.jacobian(hi, uj)).is_constant():
            return None
        if any(ca.depends_on(hi, m.u[o]) for o in others):
            return None
        h_rows.append(i)
    return h_rows or None


def find_soft_slacks(ocp: OCP) -> SoftSlacks | None:
    """The trailing pure slack inputs of ``ocp`` as a SoftSlacks, or None when there are none."""
    nu, nh = ocp.model.nu, ocp.nh
    if nh == 0:
        return None
    n = 0
    while n < nu - 1 and _is_pure_slack(ocp, nu - 1 - n, []) is not None:
        n += 1
    while n > 0:   # each row may hold one slack only: shrink the block until that holds
        block = list(range(nu - n, nu))
        rows = [_is_pure_slack(ocp, j, [o for o in block if o != j]) for j in block]
        if all(r is not None for r in rows):
            slack_of_row = [-1] * nh
            for s, r in enumerate(rows):
                for i in r:
                    slack_of_row[i] = s
            merged = [-1] * nh
            for j, r in zip(block, rows):
                if len(r) == 2 and _mirrored(ocp, j, *r):
                    merged[r[1]] = r[0]
            return SoftSlacks(n, tuple(slack_of_row), tuple(merged) if max(merged) >= 0 else ())
        n -= 1
    return None


def _mirrored(ocp: OCP, j: int, a: int, b: int) -> bool:
    """Rows a and b hold slack input j with coefficients of opposite sign and equal size, and are the same
    expression without it (checked on the casadi expressions, simplified)."""
    uj = ocp.model.u[j]
    ca_, cb = (float(ca.simplify(ca.jacobian(ocp.h[i], uj))) for i in (a, b))
    if not (ca_ * cb < 0 and abs(ca_) == abs(cb)):
        return False
    ga, gb = (ca.simplify(ca.substitute(ocp.h[i], uj, 0)) for i in (a, b))
    return bool(ca.is_equal(ga, gb, 64))


def check_soft_slacks(soft: SoftSlacks, nu: int, nh: int) -> None:
    """Raise ValueError naming what does not fit the dimensions."""
    if not 0 < soft.n < nu:
        raise ValueError(f"soft slacks: {soft.n} slack inputs of {nu}: expected 1 to {nu - 1}")
    if len(soft.slack_of_row) != nh:
        raise ValueError(f"soft slacks: {len(soft.slack_of_row)} rows given for {nh} path constraints")
    bad = [s for s in soft.slack_of_row if not -1 <= s < soft.n]
    if bad:
        raise ValueError(f"soft slacks: slack index {bad[0]} out of range -1..{soft.n - 1}")
    if soft.soft_rows == 0:
        raise ValueError("soft slacks: no path-constraint row holds a slack")
    if soft.merged_into:
        if len(soft.merged_into) != nh:
            raise ValueError(f"soft slacks: {len(soft.merged_into)} merge entries for {nh} path constraints")
        for i, m in enumerate(soft.merged_into):
            if m >= 0 and not (m < i and soft.merged_into[m] < 0 and soft.slack_of_row[m] == soft.slack_of_row[i] >= 0):
                raise ValueError(f"soft slacks: row {i} merged into row {m}: expected an earlier unmerged row "
                                 "of the same slack")


__all__ = ["SoftSlacks", "find_soft_slacks", "check_soft_slacks"]
