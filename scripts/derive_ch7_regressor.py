"""Derive the linear parameterization (7-34) of Chapter 7's translation error system.

Appendix G of the dissertation is damaged, so the regressors are derived here from
(7-23) with sympy (needed by this script only, not by armservo at run time):

    z_i* e_dot = -alpha_i A_e v_c + z_i* A_e (A^-1 p_i)^x w_c                (7-23)

Rows 1 and 2 are divided by a11 and a22 (7-34); the terms -alpha_i v_c1, -alpha_i v_c2,
-alpha_i v_c3 stay outside. What is left is a polynomial in the measurable signals
(u_i, v_i, alpha_i, w_c, v_c2, v_c3) whose coefficients are functions of the unknown
constants (a11, a12, a13, a22, a23, z_i*): one regressor entry per monomial, its
coefficient the parameter. That gives n1 = 15, n2 = 13, n3 = 5 (the text's 20/15/5
split some coefficients into sums).

Usage::

    /work/venv/bin/python scripts/derive_ch7_regressor.py          # print the table
    /work/venv/bin/python scripts/derive_ch7_regressor.py --check  # and check armservo's code

``--check`` evaluates ``armservo.control.uncalibrated_regressor``'s regressor and parameter
functions on sympy symbols and verifies that ``Y_k phi_k`` equals the derived terms
identically, and that the monomial order and pixel degrees match.
"""

from __future__ import annotations

import sys

import sympy as sp

a11, a12, a13, a22, a23, zs = sp.symbols("a11 a12 a13 a22 a23 z_star", positive=True)
u, v, al, w1, w2, w3, vc1, vc2, vc3 = sp.symbols("u v alpha w1 w2 w3 vc1 vc2 vc3", real=True)
MEAS = (u, v, al, w1, w2, w3, vc2, vc3)


def open_loop_rows() -> list[sp.Expr]:
    """Y_k phi_k of (7-34): the open-loop terms without -alpha v_ck."""
    A = sp.Matrix([[a11, a12, a13], [0, a22, a23], [0, 0, 1]])
    Ae = sp.Matrix([[a11, a12, a13 - u], [0, a22, a23 - v], [0, 0, 1]])  # A_e of (7-23)
    m = A.inv() * sp.Matrix([u, v, 1])
    w = sp.Matrix([w1, w2, w3])
    vc = sp.Matrix([vc1, vc2, vc3])
    rhs = -al * Ae * vc + zs * Ae * m.cross(w)  # (7-23): z* e_dot
    return [sp.expand(rhs[0] / a11 + al * vc1),  # (7-34) row 1: z*/a11 e1_dot + alpha vc1
            sp.expand(rhs[1] / a22 + al * vc2),  # row 2
            sp.expand(rhs[2] + al * vc3)]  # row 3


def _order_key(mon: tuple[int, ...]) -> tuple:
    # alpha terms first, then by angular-velocity component, then higher pixel degree first
    pu, pv, pa, e1, e2, e3, _, _ = mon
    wk = 0 if pa else (1 if e1 else 2 if e2 else 3)
    return (wk, -(pu + pv), -pu, -pv, mon)


def derive() -> list[list[tuple[sp.Expr, sp.Expr, int]]]:
    """Per row: (monomial, parameter, pixel degree) in the regressor's order."""
    out = []
    for row in open_loop_rows():
        terms = sp.Poly(row, *MEAS).terms()
        terms.sort(key=lambda t: _order_key(t[0]))
        entries = []
        for mon, coef in terms:
            coef = sp.factor(coef)
            if not coef.free_symbols & {a11, a12, a13, a22, a23, zs}:
                raise SystemExit(f"known coefficient {coef}: it would not be estimated")
            entries.append((sp.Mul(*[x**e for x, e in zip(MEAS, mon, strict=True)]), coef,
                            mon[0] + mon[1]))
        out.append(entries)
    return out


def check_against_armservo(table) -> None:
    """Evaluate armservo's regressor on symbols and compare with the derivation."""
    from armservo.control import uncalibrated_regressor as U

    Y1 = U.regressor_row1(u, v, al, w1, w2, w3, vc2, vc3)
    Y2 = U.regressor_row2(u, v, al, w1, w2, w3, vc3)
    Y3 = U.regressor_row3(u, v, w1, w2, w3)
    phi1, phi2, phi3 = U.true_parameters_symbols(a11, a12, a13, a22, a23, zs)
    rows = open_loop_rows()
    for k, (Y, phi, deg) in enumerate(((Y1, phi1, U.PIXEL_DEGREES[0]),
                                       (Y2, phi2, U.PIXEL_DEGREES[1]),
                                       (Y3, phi3, U.PIXEL_DEGREES[2]))):
        got = sp.expand(sum(y * p for y, p in zip(Y, phi, strict=True)))
        diff = sp.simplify(got - rows[k])
        if diff != 0:
            raise SystemExit(f"row {k + 1}: Y phi differs from (7-34) by {diff}")
        mons = [e[0] for e in table[k]]
        if list(Y) != mons:
            raise SystemExit(f"row {k + 1}: monomial order differs:\n {list(Y)}\n {mons}")
        if tuple(deg) != tuple(e[2] for e in table[k]):
            raise SystemExit(f"row {k + 1}: pixel degrees differ")
        for (mon, coef, _), p in zip(table[k], phi, strict=True):
            if sp.simplify(coef - p) != 0:
                raise SystemExit(f"row {k + 1}, {mon}: parameter {p} != {coef}")
        print(f"row {k + 1}: armservo's Y{k + 1} phi{k + 1} matches (7-34) identically "
              f"({len(Y)} parameters)")


def main(argv: list[str]) -> int:
    table = derive()
    for k, entries in enumerate(table):
        print(f"# row {k + 1}: n{k + 1} = {len(entries)}")
        for j, (mon, coef, deg) in enumerate(entries):
            print(f"  {j:2d}  Y = {str(mon):16s} deg {deg}   phi = {coef}")
    if "--check" in argv:
        check_against_armservo(table)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
