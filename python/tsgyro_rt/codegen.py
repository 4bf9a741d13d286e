"""Design-specialized C step: ``tsg_step()`` with one design's constants folded in.

The generic step of ``csrc/tsg_ctrl.c`` reads every constant from ``tsg_params_t``
and its blend plan from RAM, so it multiplies the structural zeros of A_i, walks
index tables for the blended entries and for the root products of |s|^alpha, and
keeps those factors in memory. :func:`step_source` writes the same law as C code
for one design, the way a code generator of a modelling tool would:

- every constant is a literal (``TSG_R(..)`` as in the gains header; the blend
  coefficients as the same ``TSG_R(a) - TSG_R(b)`` expressions, so that a float
  build folds them to the values ``tsg_init`` computes in float);
- terms whose coefficient is exactly 0 are left out, coefficients of exactly +-1
  become an addition or subtraction;
- |s|^e of an exponent that is a product of |s| and its square roots is written
  out as that product, with only the roots it needs; the other exponents call the
  same ``exp2``/``log2`` (or ``tsg_fast_pow2f`` under ``TSG_FAST_POW``).

The arithmetic order is that of the generic step (see :mod:`tsgyro_rt.reference`),
so the two are bit-identical. The file's skeleton (banner, includes, guard, the argument
and input checks, declarations, write-back) is ``templates/tsg_step.c.template``; the
checks themselves are the ``static inline`` functions of ``csrc/tsg_checks.h``, which the
generic step calls too. The expression printers below write the bodies.

Why leaving terms out is exact: sx, sy, sxy are finite and >= +0 and xhat is finite (a step that would make it non-finite is not taken), so
a term with a zero coefficient is +-0. Each row sum f_j starts at +0 as in the generic
step, so it is never -0 (in round-to-nearest x + y is -0 only if both are -0), and
adding +-0 to it leaves it unchanged; a blend ``a<j><k>``/``l<j><m>`` that starts at
its first non-zero term may differ from the generic one only in the sign of a zero,
which the product with a finite xhat or ey and the addition into f_j remove; a
product by 1 is exact. Every folding decision (a coefficient is 0 or +-1, an exponent
is a product of roots, an input is limited) is taken on the double value *and* on the
value a float build computes (float32-rounded constants, blend differences in float32
arithmetic): a term is left out only if it is 0 in both, and where the two precisions
plan an exponent or a limit differently the file has ``#ifdef TSG_USE_FLOAT`` branches.
The tests check bit identity on the equivalence sets in double and float, with and
without ``TSG_FAST_POW``, and on the emulated Cortex-M4F.

The generated file defines ``tsg_step()`` and ``tsg_specialized_params()``, which
returns the constants folded into the step (written out in the file, not taken from
the header, so that a header regenerated with other gains does not pass for them);
compiled with ``-DTSG_SPECIALIZED_STEP``, ``csrc/tsg_ctrl.c`` leaves out its generic
``tsg_step`` and its ``tsg_init`` accepts only parameters equal to these (anything
else is ``TSG_STATUS_ERR_ARG``). The file needs ``tsg_ctrl.h``, ``tsg_checks.h`` and
``tsg_math.h`` (and ``tsg_fastmath.h`` with ``TSG_FAST_POW``), not the design's header.

:func:`lanes_source` writes the same step over the 8 instances of a block of the
batched SIL loop (``tsg_step_lanes``, declared in ``csrc/host/tsg_sil.h``): host code,
written into each run-time build that has a specialized step (``_build``), not a file
of ``gains/`` and not firmware.
"""

from __future__ import annotations

import re
import string
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__
from .export import c_number, comment_text, params_initializer
from .params import ACTUATION_FORCE, DOB_AUGMENTED, StepParams, from_synthesis, input_count
from .reference import power_plan
from .synth import SynthesisResult

#: Version of the generated step's layout.
STEP_FORMAT = 1

_XH = ("xh0", "xh1", "xh2", "xh3")
#: A coefficient: its double value, its value in a float build, its C expression.
Coef = tuple[float, float, str]
_FACTOR = {1: "a", 2: "q2", 3: "q4", 4: "q8"}


def _first(term: str) -> str:
    """A signed term ("+x"/"-x") as the first operand of a sum: ``x`` or ``-x``."""
    return term[1:] if term[0] == "+" else term


def _sum(terms: list[str]) -> str:
    """Left-associated sum ``((t0 + t1) + t2) ..`` of terms, each given with its sign ("+x"/"-x")."""
    acc = _first(terms[0])
    for t in terms[1:]:
        acc = f"({acc} {t[0]} {t[1:]})"
    return acc


def _assign(lhs: str, terms: list[str], indent: str = "    ") -> list[str]:
    """``lhs = ((t0 + t1) + t2) ..;`` with one term per line (see :func:`_sum`)."""
    if len(terms) <= 2:
        return [f"{indent}{lhs} = {_sum(terms)};"]
    pad = " " * (len(indent) + len(lhs) + 3)
    lines = [f"{indent}{lhs} = {'(' * (len(terms) - 1)}{_first(terms[0])}"]
    lines += [f"{pad} {t[0]} {t[1:]})" for t in terms[1:]]
    lines[-1] += ";"
    return lines


def _mul_term(coef: Coef, var: str) -> str | None:
    """Signed term ``coef * var``: None for 0, ``+var``/``-var`` for +-1 (in both precisions), else
    ``+(coef * var)``."""
    d, f, expr = coef
    if d == 0.0 and f == 0.0:
        return None
    if d == f == 1.0:
        return f"+{var}"
    if d == f == -1.0:
        return f"-{var}"
    return f"+({expr} * {var})"


def _f32(x: float) -> np.float32:
    """A constant as a float build holds it: ``TSG_R(x)`` rounds the double once."""
    return np.float32(x)


def _nonzero(v: Coef) -> bool:
    """Whether a coefficient is non-zero in the double or in the float build."""
    return v[0] != 0.0 or v[1] != 0.0


def _const(a: float) -> Coef:
    """A constant: (double value, float value, C expression)."""
    return a, float(_f32(a)), c_number(a)


def _diff(a: float, b: float) -> Coef:
    """``TSG_R(a) - TSG_R(b)`` in both precisions (float: float32 arithmetic, as the compiler folds it)."""
    return a - b, float(_f32(a) - _f32(b)), f"({c_number(a)} - {c_number(b)})"


def _cross(a0: float, a1: float, a2: float, a3: float) -> Coef:
    """``(M_1 - M_2) - (M_3 - M_4)`` in both precisions."""
    d = (a0 - a1) - (a2 - a3)
    f = (_f32(a0) - _f32(a1)) - (_f32(a2) - _f32(a3))
    return d, float(f), f"(({c_number(a0)} - {c_number(a1)}) - ({c_number(a2)} - {c_number(a3)}))"


def _bilinear(m4: Coef | None, mx: Coef, my: Coef, mxy: Coef) -> list[str]:
    """Terms of ``((m4 + sx mx) + sy my) + sxy mxy`` without those that are 0 in both precisions."""
    terms = []
    if m4 is not None and _nonzero(m4):
        terms.append(f"+{m4[2]}")
    for c, var in ((mx, "sx"), (my, "sy"), (mxy, "sxy")):
        if _nonzero(c):
            terms.append(f"+({var} * {c[2]})")
    return terms


def _power(plan: tuple[int, int, int, int] | None) -> str | None:
    """The product of factors of a planned power (ones left out), or None for exp2/log2."""
    if plan is None:
        return None
    factors = [_FACTOR[i] for i in plan if i != 0]
    acc = factors[0]
    for f in factors[1:]:
        acc = f"({acc} * {f})"
    return acc


def _sliding(j: int, p: StepParams) -> tuple[str, str]:
    """Label and C expression of the sliding variable of input j: s = r - xhat (paper mode), or
    sigma = (r_v - xhat_v) + lam (r_p - xhat_p) (force mode, DESIGN.md section 6.2)."""
    if int(p.actuation) == ACTUATION_FORCE:
        return (f"axis {'xy'[j]} (sigma)",
                f"(r[{j + 2}] - xh{j + 2}) + ({c_number(float(p.lam[j]))} * (r[{j}] - xh{j}))")
    return f"state {j + 1}", f"r[{j}] - xh{j}"


def _plan(j: int, p: StepParams, alpha_plan: float, beta_plan: float
          ) -> tuple[float, float, str | None, str | None, int, str, str]:
    """What the switching term of input j is made of, for the exponents as a build holds them:
    alpha, beta, the products for |s|^alpha and |s|^beta (None: exp2/log2), the number of square
    roots they need, the C expression of s, and the comment line that says so."""
    alpha, beta = float(p.alpha[j]), float(p.beta[j])
    ia, ib = power_plan(alpha_plan), power_plan(beta_plan)
    pa, pb = _power(ia), _power(ib)
    used = {i for plan in (ia, ib) if plan is not None for i in plan}
    roots = max(used) - 1 if used and max(used) >= 2 else 0
    label, sexpr = _sliding(j, p)
    comment = (f"    /* {label}: |s|^{alpha!r} {'by exp2/log2' if pa is None else '= ' + pa}, "
               f"|s|^{beta!r} {'by exp2/log2' if pb is None else '= ' + pb} */")
    return alpha, beta, pa, pb, roots, sexpr, comment


def _switching_block(j: int, p: StepParams, alpha_plan: float, beta_plan: float) -> list[str]:
    """Statements of g{j} with |s|^alpha, |s|^beta planned for the exponents as a build holds them."""
    alpha, beta, pa, pb, roots, sexpr, comment = _plan(j, p, alpha_plan, beta_plan)
    out = [comment,
           f"    s = {sexpr};",
           f"    g{j} = TSG_ZERO;",
           "    if (s != TSG_ZERO) {",
           "        tsg_real_t a = TSG_FABS(s);"]
    prev = "a"
    for name in ("q2", "q4", "q8")[:roots]:
        out.append(f"        tsg_real_t {name} = TSG_SQRT({prev});")
        prev = name
    out += ["        tsg_real_t pa;", "        tsg_real_t pb;", "        tsg_real_t t;"]
    if pa is None or pb is None:
        out += ["#ifdef TSG_FAST_POW",
                "        float fa;",
                "        float fb;",
                f"        tsg_fast_pow2f((float)a, (float){c_number(alpha)}, (float){c_number(beta)}, &fa, &fb);",
                f"        pa = {'(tsg_real_t)fa' if pa is None else pa};",
                f"        pb = {'(tsg_real_t)fb' if pb is None else pb};",
                "#else",
                "        tsg_real_t lg = TSG_LOG2(a);",
                f"        pa = {f'TSG_EXP2({c_number(alpha)} * lg)' if pa is None else pa};",
                f"        pb = {f'TSG_EXP2({c_number(beta)} * lg)' if pb is None else pb};",
                "#endif"]
    else:
        out += [f"        pa = {pa};", f"        pb = {pb};"]
    out += [f"        t = ({c_number(p.eta[j])} * pa) + ({c_number(p.chi[j])} * pb);",
            f"        g{j} = (s > TSG_ZERO) ? t : -t;",
            "    }"]
    return out


def _switching(j: int, p: StepParams, block: Callable[[int, StepParams, float, float], list[str]] | None = None
               ) -> list[str]:
    """C statements of state j's switching term g{j} (as tsg_switching in csrc/tsg_ctrl.c), written by
    ``block`` (default :func:`_switching_block`; :func:`_switching_lanes` for the lanes).

    The generic step plans each exponent as its build holds it; where the float-rounded
    exponents plan differently from the doubles (e.g. 0.5 + 2^-40 is 0.5 in float), the
    two plans go into ``#ifdef TSG_USE_FLOAT`` branches.
    """
    write = _switching_block if block is None else block
    alpha, beta = float(p.alpha[j]), float(p.beta[j])
    af, bf = float(_f32(alpha)), float(_f32(beta))
    double = write(j, p, alpha, beta)
    if (power_plan(alpha), power_plan(beta)) == (power_plan(af), power_plan(bf)):
        return double
    return ["#ifdef TSG_USE_FLOAT"] + write(j, p, af, bf) + ["#else"] + double + ["#endif"]


def _rows(p: StepParams) -> tuple[list[str], list[str]]:
    """Declarations and statements of f0..f3 = sum_i w_i (A_i xhat + L_i ey) + E lhat, reference order.

    The blended entries (those of A that differ between rules in either precision, all
    of L) are computed first as ``a<j><k>`` and ``l<j><m>``, then each row is summed.
    """
    A = p.A.tolist()
    L = p.L.tolist()
    decls: list[str] = []
    blends: list[str] = []
    rows: list[str] = []
    for j in range(4):
        terms = ["+TSG_ZERO"]
        for k in range(4):  # the entries of A that differ between rules
            m = [A[i][j][k] for i in range(4)]
            parts = _bilinear(None, _diff(m[2], m[3]), _diff(m[1], m[3]), _cross(*m))
            if parts:
                decls.append(f"a{j}{k}")
                blends += _assign(f"a{j}{k}", parts)
                terms.append(f"+(a{j}{k} * {_XH[k]})")
        for k in range(4):  # rule 4's row
            t = _mul_term(_const(A[3][j][k]), _XH[k])
            if t is not None:
                terms.append(t)
        for c, ey in enumerate(("ey0", "ey1")):  # blended L
            m = [L[i][j][c] for i in range(4)]
            parts = _bilinear(_const(m[3]), _diff(m[2], m[3]), _diff(m[1], m[3]), _cross(*m))
            if parts:
                decls.append(f"l{j}{c}")
                blends += _assign(f"l{j}{c}", parts)
                terms.append(f"+(l{j}{c} * {ey})")
        if j >= 2:
            terms.append(f"+lh{j - 2}")
        rows += _assign(f"f{j}", terms)
    return decls, blends + rows


def _dhat(p: StepParams) -> tuple[list[str], list[str]]:
    """Declarations and statements of the augmented DOB's update ``dhat+ = dhat + h sum_i w_i M_i ey``.

    The blended gains ``m<l><c> = ((M_4 + sx Mx) + sy My) + sxy Mxy`` are printed as the blended L
    (terms that are 0 in both precisions left out; a gain that is 0 in every rule is
    ``TSG_ZERO``, as the generic blend of zeros is +0), then
    ``ln<l> = lh<l> + h ((m<l>0 ey0) + (m<l>1 ey1))`` in the generic step's order.
    """
    M = p.M.tolist()
    decls: list[str] = []
    lines: list[str] = []
    for m in range(2):
        for c in range(2):
            g = [M[i][m][c] for i in range(4)]
            parts = _bilinear(_const(g[3]), _diff(g[2], g[3]), _diff(g[1], g[3]), _cross(*g))
            decls.append(f"m{m}{c}")
            lines += _assign(f"m{m}{c}", parts if parts else ["+TSG_ZERO"])
    hh = c_number(p.h)
    lines += [f"    ln{m} = lh{m} + ({hh} * ((m{m}0 * ey0) + (m{m}1 * ey1)));" for m in range(2)]
    return decls, lines


def _limits(p: StepParams) -> list[str]:
    """The clamps of the limited inputs (a limit that is 0 in float only clamps the double build)."""
    out = []
    for j in range(input_count(p)):
        um = float(p.u_max[j])
        if um > 0.0:
            only_double = not _f32(um) > 0.0
            out += ["#ifndef TSG_USE_FLOAT"] if only_double else []
            out += [f"    if (u{j} > {c_number(um)}) {{",
                    f"        u{j} = {c_number(um)};",
                    "        st |= TSG_STATUS_SATURATED;",
                    f"    }} else if (u{j} < -{c_number(um)}) {{",
                    f"        u{j} = -{c_number(um)};",
                    "        st |= TSG_STATUS_SATURATED;",
                    "    } else {",
                    "        /* inside the limits */",
                    "    }"]
            out += ["#endif"] if only_double else []
    return out


def step_text(result: SynthesisResult, header: str = "", step: str | None = None, command: str | None = None) -> str:
    """The specialized step of a verified design (what ``tsgyro-rt synth --step`` writes).

    Parameters
    ----------
    result : SynthesisResult
    header : str
        File name of the gains header written with it, for the banner (optional).
    step : str, optional
        File name of the step file, for the banner (default ``<name>_step.c``).
    command : str, optional
        The command that regenerates the file, for the banner (``export.synth_command``).

    Returns
    -------
    str
    """
    d = result.design
    return step_source(from_synthesis(result), d.name, header, Path(d.source).name, step, command)


def step_source(params: StepParams, name: str, header: str = "", source: str = "", step: str | None = None,
                command: str | None = None) -> str:
    """The C source of a design-specialized ``tsg_step()``.

    Parameters
    ----------
    params : StepParams
        The design's step constants (those its gains header holds).
    name : str
        Design name (the header's ``TSG_<NAME>_PARAMS_INIT``).
    header : str
        File name of the design's gains header, for the banner (the step file does not
        include it: it holds its own copy of the constants).
    source : str
        Design file name for the banner.
    step : str, optional
        This file's name for the banner (default ``<name>_step.c``).
    command : str, optional
        The command that regenerates the file, for the banner (replaces the default line).

    Returns
    -------
    str
        The file's text (deterministic: same parameters, same bytes).
    """
    up = name.upper()
    header, source = comment_text(header), comment_text(source)
    step = comment_text(step) if step is not None else None
    init_lines = params_initializer(params)
    decls, rows = _rows(params)
    use_sxy = any("sxy" in line for line in rows + _dhat(params)[1]) if int(params.dob_method) == DOB_AUGMENTED \
        else any("sxy" in line for line in rows)
    regen = f"tsgyro-rt synth {source or name + '.toml'}" + (f" --header {header}" if header else "")
    declarations = ["    tsg_real_t sx;", "    tsg_real_t sy;", *(["    tsg_real_t sxy;"] if use_sxy else []),
                    "    tsg_real_t ey0;", "    tsg_real_t ey1;"]
    nu = input_count(params)
    force = int(params.actuation) == ACTUATION_FORCE
    for group, n in (("xh", 4), ("lh", 2), ("g", nu), ("f", 4), ("u", nu), ("xn", 4), ("ln", 2)):
        declarations += [f"    tsg_real_t {group}{i};" for i in range(n)]
    declarations += [f"    tsg_real_t {d};" for d in decls]
    switching = [line for j in range(nu) for line in _switching(j, params)]
    hh = c_number(params.h)
    if force:  # u = (v_v - f_v) + lam (v_p - f_p) + g; B = [0; I2]
        control = [f"    u{j} = ((v[{j + 2}] - f{j + 2}) + ({c_number(float(params.lam[j]))} * (v[{j}] - f{j}))) + g{j};"
                   for j in range(2)]
        control += _limits(params)
        control += [f"    xn{j} = xh{j} + ({hh} * f{j});" for j in range(2)]
        control += [f"    xn{j} = xh{j} + ({hh} * (f{j} + u{j - 2}));" for j in range(2, 4)]
        check_inputs = "tsg_check_step_inputs_n(y, r, v, u, 2)"
        probe = ("    z = (((((((u0 - u0) + (u1 - u1)) + (xn0 - xn0)) + (xn1 - xn1)) + (xn2 - xn2)) + (xn3 - xn3)) +\n"
                 "         (ln0 - ln0)) + (ln1 - ln1);")
        zero_u = "tsg_zero_u_n(u, 2)"
    else:
        control = [f"    u{j} = (v[{j}] - f{j}) + g{j};" for j in range(4)]
        control += _limits(params)
        control += [f"    xn{j} = xh{j} + ({hh} * (f{j} + u{j}));" for j in range(4)]
        check_inputs = "tsg_check_step_inputs(y, r, v, u)"
        probe = ("    z = (((((((((u0 - u0) + (u1 - u1)) + (u2 - u2)) + (u3 - u3)) + (xn0 - xn0)) + (xn1 - xn1)) +\n"
                 "            (xn2 - xn2)) + (xn3 - xn3)) + (ln0 - ln0)) + (ln1 - ln1);")
        zero_u = "tsg_zero_u(u)"
    if int(params.dob_method) == DOB_AUGMENTED:  # dhat+ = dhat + h M(w) ey (DESIGN.md section 4.1)
        mdecls, dhat = _dhat(params)
        declarations += [f"    tsg_real_t {d};" for d in mdecls]
        control += dhat
    else:
        control += [f"    ln{m} = ({c_number(params.ad)} * lh{m}) + ({c_number(params.bd)} * ey{m});"
                    for m in range(2)]
    write_u = "\n".join(f"    u[{j}] = u{j};" for j in range(nu))
    return _template("tsg_step.c.template").substitute(
        version=__version__, step_format=STEP_FORMAT, up=up,
        design_line=name + (f" ({source})" if source else "")
        + (f"; the constants of {header} (TSG_{up}_PARAMS_INIT)" if header else ""),
        regenerate=command or regen + " --step " + (step or name + "_step.c"),
        params_init="\n".join([init_lines[0], *("    " + x for x in init_lines[1:])]),
        declarations="\n".join(declarations), switching="\n".join(switching),
        inv_xmax2=c_number(params.inv_xmax2), inv_ymax2=c_number(params.inv_ymax2),
        premise_product="    sxy = sx * sy;\n" if use_sxy else "", rows="\n".join(rows), control="\n".join(control),
        check_inputs=check_inputs, probe=probe, zero_u=zero_u, write_u=write_u,
        dob_comment="augmented DOB: dhat += h M(w) ey" if int(params.dob_method) == DOB_AUGMENTED
        else "DOB filter (exact ZOH)")


# --------------------------------------------------------------------------------------
# The step over the lanes of the batched loop (host builds only)
# --------------------------------------------------------------------------------------

#: Locals of the scalar step that become one value per lane (arrays indexed by the lane l).
_LANE_VARS = [(re.compile(r"\bxh([0-3])\b"), r"XH\1[l]"), (re.compile(r"\blh([01])\b"), r"LH\1[l]"),
              (re.compile(r"\bg([0-3])\b"), r"G\1[l]")]


def _lane(text: str) -> str:
    """A statement of the scalar step with its per-lane inputs indexed by the lane (``xh0`` -> ``XH0[l]``)."""
    for rx, rep in _LANE_VARS:
        text = rx.sub(rep, text)
    return text


def _switching_lanes(j: int, p: StepParams, alpha_plan: float, beta_plan: float) -> list[str]:
    """``G<j>[l]`` of every lane: the statements of :func:`_switching_block` as loops over the lanes.

    ``if (s != 0)`` becomes a select (the roots and products of s = 0 are 0, the select
    gives +0 as the scalar step does), so that the loop vectorizes; ``exp2``/``log2`` (or
    ``tsg_fast_pow2f``) stay calls, in a loop of their own, for the lanes with s != 0.
    """
    alpha, beta, pa, pb, roots, sexpr, comment = _plan(j, p, alpha_plan, beta_plan)
    out = [comment]
    root_lines = []
    prev = "a"
    for name in ("q2", "q4", "q8")[:roots]:
        root_lines.append(f"        const tsg_real_t {name} = TSG_SQRT({prev});")
        prev = name
    if pa is None or pb is None:
        out += ["    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
                f"        S[l] = {_lane(sexpr)};",
                "        AS[l] = TSG_FABS(S[l]);",
                "    }",
                "    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
                *(["        PA[l] = TSG_ZERO;"] if pa is None else []),
                *(["        PB[l] = TSG_ZERO;"] if pb is None else []),
                "        if (S[l] != TSG_ZERO) {",
                "#ifdef TSG_FAST_POW",
                "            float fa;",
                "            float fb;",
                f"            tsg_fast_pow2f((float)AS[l], (float){c_number(alpha)}, (float){c_number(beta)}, &fa, &fb);",
                "            PA[l] = (tsg_real_t)fa;" if pa is None else "            (void)fa;",
                "            PB[l] = (tsg_real_t)fb;" if pb is None else "            (void)fb;",
                "#else",
                "            const tsg_real_t lg = TSG_LOG2(AS[l]);",
                *([f"            PA[l] = TSG_EXP2({c_number(alpha)} * lg);"] if pa is None else []),
                *([f"            PB[l] = TSG_EXP2({c_number(beta)} * lg);"] if pb is None else []),
                "#endif",
                "        }",
                "    }",
                "    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
                "        const tsg_real_t s = S[l];",
                "        const tsg_real_t a = AS[l];",
                "        (void)a;",
                *root_lines,
                f"        const tsg_real_t pa = {'PA[l]' if pa is None else pa};",
                f"        const tsg_real_t pb = {'PB[l]' if pb is None else pb};"]
    else:
        out += ["    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
                f"        const tsg_real_t s = {_lane(sexpr)};",
                "        const tsg_real_t a = TSG_FABS(s);",
                *root_lines,
                f"        const tsg_real_t pa = {pa};",
                f"        const tsg_real_t pb = {pb};"]
    out += [f"        const tsg_real_t t = ({c_number(p.eta[j])} * pa) + ({c_number(p.chi[j])} * pb);",
            f"        G{j}[l] = (s != TSG_ZERO) ? ((s > TSG_ZERO) ? t : -t) : TSG_ZERO;",
            "    }"]
    return out


def _calls(p: StepParams, single: bool, exponents: str = "ab") -> bool:
    """Whether a switching term calls exp2/log2 (or tsg_fast_pow2f) for one of its ``exponents`` ("a":
    alpha, "b": beta) in the plan of the double build or (``single``) of the float build."""
    return any(power_plan(float(_f32(float(e))) if single else float(e)) is None
               for j in range(input_count(p))
               for e in ([p.alpha[j]] if "a" in exponents else []) + ([p.beta[j]] if "b" in exponents else []))


def _declare(names: list[str], double: bool, single: bool) -> list[str]:
    """Declarations of lane arrays used by the double build, the float build or both (``#if`` around)."""
    decl = [f"    tsg_real_t {a}[TSG_SIL_LANES];" for a in names]
    if not decl or not (double or single):
        return []
    if double and single:
        return decl
    return ["#ifndef TSG_USE_FLOAT" if double else "#ifdef TSG_USE_FLOAT", *decl, "#endif"]


def _limited(p: StepParams) -> list[tuple[int, str, bool]]:
    """The limited inputs: (j, the limit's C literal, limited in the double build only)."""
    return [(j, c_number(float(p.u_max[j])), not _f32(float(p.u_max[j])) > 0.0)
            for j in range(input_count(p)) if float(p.u_max[j]) > 0.0]


def lanes_source(params: StepParams) -> str:
    """The C source of ``tsg_step_lanes()``: the design-specialized step over the ``TSG_SIL_LANES``
    instances of a block of the batched SIL loop at once (csrc/host/tsg_sil.h).

    A host-only companion of :func:`step_source`, written at build time into a run-time
    build that has the specialized step (not a file of gains/, not firmware). The same
    statements as the specialized step (:func:`_rows`, :func:`_dhat`, the switching terms,
    the limits), each lane's in the same order, as loops over the lanes that the compiler
    vectorizes: branches become selects (a clamp's and a limit's status bits are set
    after the loop), ``exp2``/``log2`` stay calls in loops of their own. Lanes whose
    pointers or inputs the checks refuse make the whole block take ``tsg_step()`` one
    lane at a time; a lane whose results are not finite gets the scalar step's
    ``TSG_STATUS_ERR_NUMERIC``, its u = 0 and its state untouched. The results are the
    scalar step's to the bit (tests/test_lanes.py).

    Parameters
    ----------
    params : StepParams
        The constants of the specialized step (its header's).

    Returns
    -------
    str
    """
    p = params
    nu = input_count(p)
    force = int(p.actuation) == ACTUATION_FORCE
    decls, rows = _rows(p)
    hh = c_number(p.h)
    limited = _limited(p)
    if force:
        control = [f"        u{j} = ((v[{j + 2}] - f{j + 2}) + ({c_number(float(p.lam[j]))} * (v[{j}] - f{j}))) + g{j};"
                   for j in range(2)]
    else:
        control = [f"        u{j} = (v[{j}] - f{j}) + g{j};" for j in range(4)]
    for j, c, only_double in limited:
        control += (["#ifndef TSG_USE_FLOAT"] if only_double else []) + [
            f"        UR{j}[l] = u{j};",
            f"        u{j} = (u{j} > {c}) ? {c} : ((u{j} < -{c}) ? -{c} : u{j});"] + (["#endif"] if only_double else [])
    if force:
        control += [f"        xn{j} = xh{j} + ({hh} * f{j});" for j in range(2)]
        control += [f"        xn{j} = xh{j} + ({hh} * (f{j} + u{j - 2}));" for j in range(2, 4)]
        probe = ("        z = (((((((u0 - u0) + (u1 - u1)) + (xn0 - xn0)) + (xn1 - xn1)) + (xn2 - xn2)) + (xn3 - xn3)) +\n"
                 "             (ln0 - ln0)) + (ln1 - ln1);")
        check_inputs = "tsg_check_step_inputs_n(y[l], r, v, scratch, 2)"
        zero_u = "tsg_zero_u_n(u[l], 2)"
    else:
        control += [f"        xn{j} = xh{j} + ({hh} * (f{j} + u{j}));" for j in range(4)]
        probe = ("        z = (((((((((u0 - u0) + (u1 - u1)) + (u2 - u2)) + (u3 - u3)) + (xn0 - xn0)) + (xn1 - xn1)) +\n"
                 "                (xn2 - xn2)) + (xn3 - xn3)) + (ln0 - ln0)) + (ln1 - ln1);")
        check_inputs = "tsg_check_step_inputs(y[l], r, v, scratch)"
        zero_u = "tsg_zero_u(u[l])"
    mdecls: list[str] = []
    if int(p.dob_method) == DOB_AUGMENTED:
        mdecls, dhat = _dhat(p)
        control += ["    " + line for line in dhat]
    else:
        control += [f"        ln{m} = ({c_number(p.ad)} * lh{m}) + ({c_number(p.bd)} * ey{m});" for m in range(2)]
    body_vars = ["sx", "sy", "sxy", "ey0", "ey1", *[f"f{i}" for i in range(4)], *[f"u{i}" for i in range(nu)],
                 *[f"xn{i}" for i in range(4)], "ln0", "ln1", "z", *decls, *mdecls]
    arrays = ([f"XH{k}" for k in range(4)] + ["LH0", "LH1", "Y0", "Y1"] + [f"G{k}" for k in range(nu)]
              + [f"U{k}" for k in range(nu)] + [f"XN{k}" for k in range(4)] + ["LN0", "LN1", "Z", "SXR", "SYR"])
    declarations = ([f"    tsg_real_t {a}[TSG_SIL_LANES];" for a in arrays]
                    + _declare([f"UR{j}" for j, _, only in limited if not only], True, True)
                    + _declare([f"UR{j}" for j, _, only in limited if only], True, False)
                    + _declare(["S", "AS"], _calls(p, False), _calls(p, True))
                    + _declare(["PA"], _calls(p, False, "a"), _calls(p, True, "a"))
                    + _declare(["PB"], _calls(p, False, "b"), _calls(p, True, "b")))
    sat = []
    for j, c, only_double in limited:
        sat += (["#ifndef TSG_USE_FLOAT"] if only_double else []) + [
            f"            if ((UR{j}[l] > {c}) || (UR{j}[l] < -{c})) {{",
            "                s0 |= TSG_STATUS_SATURATED;",
            "            }"] + (["#endif"] if only_double else [])
    lines = [
        f"/* Autogenerated by tsgyro-rt {__version__}: tsg_step_lanes() of a run-time host build (the batched",
        " * SIL loop's step over a block of instances; python/tsgyro_rt/codegen.py, lanes_source()). */",
        "#if defined(__GNUC__) && !defined(__clang__)",
        "/* the selects of the loops may be evaluated for every lane: no trap is raised anyway, the values are",
        " * IEEE's (round to nearest, no contraction) */",
        "#pragma GCC optimize(\"no-trapping-math\")",
        "#endif",
        "#include \"tsg_ctrl.h\"",
        "#include \"tsg_checks.h\"",
        "#include \"tsg_math.h\"",
        "#include \"host/tsg_sil.h\"",
        "#ifdef TSG_FAST_POW",
        "#include \"tsg_fastmath.h\"",
        "#endif",
        "",
        "#include <stddef.h>",
        "",
        "#if defined(__x86_64__) && defined(__linux__) && defined(__has_attribute)",
        "#if __has_attribute(target_clones)",
        "#define TSG_LANES_CLONES __attribute__((target_clones(\"avx512f\", \"avx2\", \"default\")))",
        "#endif",
        "#endif",
        "#ifndef TSG_LANES_CLONES",
        "#define TSG_LANES_CLONES",
        "#endif",
        "",
        "TSG_LANES_CLONES void tsg_step_lanes(tsg_instance_t *const inst[], const tsg_real_t y[][2], const tsg_real_t r[4],",
        "                                     const tsg_real_t v[4], tsg_real_t u[][4], uint32_t st[])",
        "{",
        *declarations,
        "    size_t l;",
        "    int ok = 1;",
        "    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
        "        tsg_real_t scratch[TSG_NU_MAX];",
        "        ok = ok && (tsg_check_step_args(inst[l], y[l], r, v, u[l]) == TSG_STATUS_OK) &&",
        f"             ({check_inputs} == TSG_STATUS_OK);",
        "    }",
        "    if (!ok) { /* a lane the checks refuse: the block by the scalar step, which reports it */",
        "        for (l = 0u; l < TSG_SIL_LANES; ++l) {",
        "            st[l] = tsg_step(inst[l], y[l], r, v, u[l]);",
        "        }",
        "        return;",
        "    }",
        "    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
        *[f"        XH{k}[l] = inst[l]->xhat[{k}];" for k in range(4)],
        *[f"        LH{k}[l] = inst[l]->lhat[{k}];" for k in range(2)],
        "        Y0[l] = y[l][0];",
        "        Y1[l] = y[l][1];",
        "    }",
        "",
        "    /* switching terms: sign(s) (eta |s|^alpha + chi |s|^beta), s = r - xhat, 0 for s = 0 */",
        *[line for j in range(nu) for line in _switching(j, p, _switching_lanes)],
        "",
        "    /* premises, blended observer, u, observer and DOB updates: lane by lane, the scalar step's order */",
        "    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
        *[f"        tsg_real_t {d};" for d in body_vars],
        f"        sx = Y0[l] * Y0[l] * {c_number(p.inv_xmax2)};",
        f"        sy = Y1[l] * Y1[l] * {c_number(p.inv_ymax2)};",
        "        SXR[l] = sx;",
        "        SYR[l] = sy;",
        "        sx = (sx > TSG_ONE) ? TSG_ONE : sx;",
        "        sy = (sy > TSG_ONE) ? TSG_ONE : sy;",
        "        sxy = sx * sy;",
        "        ey0 = Y0[l] - XH0[l];",
        "        ey1 = Y1[l] - XH1[l];",
        *["    " + _lane(line) for line in rows],
        *[_lane(line) for line in control],
        probe,
        "        (void)sxy;",
        *[f"        U{k}[l] = u{k};" for k in range(nu)],
        *[f"        XN{k}[l] = xn{k};" for k in range(4)],
        *[f"        LN{k}[l] = ln{k};" for k in range(2)],
        "        Z[l] = z;",
        "    }",
        "",
        "    /* finite results: write back, with the status bits of the clamps and limits */",
        "    for (l = 0u; l < TSG_SIL_LANES; ++l) {",
        "        if (!(Z[l] == Z[l])) {",
        f"            {zero_u};",
        "            st[l] = TSG_STATUS_ERR_NUMERIC;",
        "        } else {",
        "            tsg_status_t s0 = TSG_STATUS_OK;",
        "            if (SXR[l] > TSG_ONE) {",
        "                s0 |= TSG_STATUS_CLAMP_X;",
        "            }",
        "            if (SYR[l] > TSG_ONE) {",
        "                s0 |= TSG_STATUS_CLAMP_Y;",
        "            }",
        *sat,
        *[f"            inst[l]->xhat[{k}] = XN{k}[l];" for k in range(4)],
        *[f"            inst[l]->lhat[{k}] = LN{k}[l];" for k in range(2)],
        *[f"            u[l][{k}] = U{k}[l];" for k in range(nu)],
        "            st[l] = s0;",
        "        }",
        "    }",
        "}",
    ]
    return "\n".join(lines) + "\n"


def _template(name: str) -> string.Template:
    """A C skeleton of ``tsgyro_rt/templates/`` (``${name}`` placeholders, filled by ``substitute``)."""
    return string.Template((Path(__file__).parent / "templates" / name).read_text(encoding="utf-8"))


def step_file_name(header: str | Path) -> str:
    """Default name of the generated step beside a header: ``<stem>_step.c``."""
    return f"{Path(header).stem}_step.c"


__all__ = ["STEP_FORMAT", "step_text", "step_source", "step_file_name", "lanes_source"]
