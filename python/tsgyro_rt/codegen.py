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
so the two are bit-identical: a left-out term is +-0, and each row sum starts at
+0, so it is never -0 and adding +-0 leaves it unchanged; a product by 1 is exact.
The tests check this on the equivalence sets in double and float, with and
without ``TSG_FAST_POW``, and on the emulated Cortex-M4F.

The generated file defines ``tsg_step()`` and ``tsg_specialized_params()``;
compiled with ``-DTSG_SPECIALIZED_STEP``, ``csrc/tsg_ctrl.c`` leaves out its
generic ``tsg_step`` and its ``tsg_init`` accepts only parameters equal to the
design's (anything else is ``TSG_STATUS_ERR_ARG``).
"""

from __future__ import annotations

from pathlib import Path

from . import __version__
from .export import c_number
from .params import StepParams, from_synthesis
from .reference import power_plan
from .synth import SynthesisResult

#: Version of the generated step's layout.
STEP_FORMAT = 1

_XH = ("xh0", "xh1", "xh2", "xh3")
_FACTOR = {1: "a", 2: "q2", 3: "q4", 4: "q8"}


def _sum(terms: list[str]) -> str:
    """Left-associated sum ``((t0 + t1) + t2) ..`` of terms, each given with its sign ("+x"/"-x")."""
    first = terms[0]
    acc = first[1:] if first[0] == "+" else f"-{first[1:]}"
    for t in terms[1:]:
        acc = f"({acc} {t[0]} {t[1:]})"
    return acc


def _assign(lhs: str, terms: list[str], indent: str = "    ") -> list[str]:
    """``lhs = ((t0 + t1) + t2) ..;`` with one term per line (see :func:`_sum`)."""
    if len(terms) <= 2:
        return [f"{indent}{lhs} = {_sum(terms)};"]
    first = terms[0][1:] if terms[0][0] == "+" else f"-{terms[0][1:]}"
    pad = " " * (len(indent) + len(lhs) + 3)
    lines = [f"{indent}{lhs} = {'(' * (len(terms) - 1)}{first}"]
    lines += [f"{pad} {t[0]} {t[1:]})" for t in terms[1:]]
    lines[-1] += ";"
    return lines


def _mul_term(coef: float, coef_expr: str, var: str) -> str | None:
    """Signed term ``coef * var``: None for 0, ``+var``/``-var`` for +-1, else ``+(coef * var)``."""
    if coef == 0.0:
        return None
    if coef == 1.0:
        return f"+{var}"
    if coef == -1.0:
        return f"-{var}"
    return f"+({coef_expr} * {var})"


def _diff(a: float, b: float) -> tuple[float, str]:
    return a - b, f"({c_number(a)} - {c_number(b)})"


def _bilinear(m4: tuple[float, str] | None, mx: tuple[float, str], my: tuple[float, str],
              mxy: tuple[float, str]) -> list[str]:
    """Terms of ``((m4 + sx mx) + sy my) + sxy mxy`` without the zero ones (empty if all are zero)."""
    terms = []
    if m4 is not None and m4[0] != 0.0:
        terms.append(f"+{m4[1]}")
    for (val, expr), var in ((mx, "sx"), (my, "sy"), (mxy, "sxy")):
        if val != 0.0:
            terms.append(f"+({var} * {expr})")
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


def _switching(j: int, p: StepParams) -> list[str]:
    """C statements of state j's switching term g{j} (as tsg_switching in csrc/tsg_ctrl.c)."""
    alpha, beta = float(p.alpha[j]), float(p.beta[j])
    ia, ib = power_plan(alpha), power_plan(beta)
    pa, pb = _power(ia), _power(ib)
    used = {i for plan in (ia, ib) if plan is not None for i in plan}
    roots = max(used) - 1 if used and max(used) >= 2 else 0
    out = [f"    /* state {j + 1}: |s|^{alpha!r} {'by exp2/log2' if pa is None else '= ' + pa}, "
           f"|s|^{beta!r} {'by exp2/log2' if pb is None else '= ' + pb} */",
           f"    s = r[{j}] - xh{j};",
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


def _rows(p: StepParams) -> tuple[list[str], list[str]]:
    """Declarations and statements of f0..f3 = sum_i w_i (A_i xhat + L_i ey) + E lhat, reference order.

    The blended entries (those of A that differ between rules, all of L) are computed
    first as ``a<j><k>`` and ``l<j><m>``, then each row is summed.
    """
    A = p.A.tolist()
    L = p.L.tolist()
    decls: list[str] = []
    blends: list[str] = []
    rows: list[str] = []
    for j in range(4):
        terms = ["+TSG_ZERO"]
        for k in range(4):  # the entries of A that differ between rules
            cx = _diff(A[2][j][k], A[3][j][k])
            cy = _diff(A[1][j][k], A[3][j][k])
            cxy = ((A[0][j][k] - A[1][j][k]) - cx[0],
                   f"(({c_number(A[0][j][k])} - {c_number(A[1][j][k])}) - {cx[1]})")
            parts = _bilinear(None, cx, cy, cxy)
            if parts:
                decls.append(f"a{j}{k}")
                blends += _assign(f"a{j}{k}", parts)
                terms.append(f"+(a{j}{k} * {_XH[k]})")
        for k in range(4):  # rule 4's row
            t = _mul_term(A[3][j][k], c_number(A[3][j][k]), _XH[k])
            if t is not None:
                terms.append(t)
        for m, ey in enumerate(("ey0", "ey1")):  # blended L
            l4 = L[3][j][m]
            lx = _diff(L[2][j][m], L[3][j][m])
            ly = _diff(L[1][j][m], L[3][j][m])
            lxy = ((L[0][j][m] - L[1][j][m]) - lx[0],
                   f"(({c_number(L[0][j][m])} - {c_number(L[1][j][m])}) - {lx[1]})")
            parts = _bilinear((l4, c_number(l4)), lx, ly, lxy)
            if parts:
                decls.append(f"l{j}{m}")
                blends += _assign(f"l{j}{m}", parts)
                terms.append(f"+(l{j}{m} * {ey})")
        if j >= 2:
            terms.append(f"+lh{j - 2}")
        rows += _assign(f"f{j}", terms)
    return decls, blends + rows


def _limits(p: StepParams) -> list[str]:
    out = []
    for j in range(4):
        um = float(p.u_max[j])
        if um > 0.0:
            out += [f"    if (u{j} > {c_number(um)}) {{",
                    f"        u{j} = {c_number(um)};",
                    "        st |= TSG_STATUS_SATURATED;",
                    f"    }} else if (u{j} < -{c_number(um)}) {{",
                    f"        u{j} = -{c_number(um)};",
                    "        st |= TSG_STATUS_SATURATED;",
                    "    } else {",
                    "        /* inside the limits */",
                    "    }"]
    return out


def step_text(result: SynthesisResult, header: str, step: str | None = None) -> str:
    """The specialized step of a verified design (what ``tsgyro-rt synth --step`` writes).

    Parameters
    ----------
    result : SynthesisResult
    header : str
        File name of the design's gains header (included by the step file).
    step : str, optional
        File name of the step file, for the banner (default ``<name>_step.c``).

    Returns
    -------
    str
    """
    d = result.design
    return step_source(from_synthesis(result), d.name, header, Path(d.source).name, step)


def step_source(params: StepParams, name: str, header: str, source: str = "", step: str | None = None) -> str:
    """The C source of a design-specialized ``tsg_step()``.

    Parameters
    ----------
    params : StepParams
        The design's step constants (those the header of ``header`` holds).
    name : str
        Design name (the header's ``TSG_<NAME>_PARAMS_INIT``).
    header : str
        File name of the design's gains header, as the generated file includes it.
    source : str
        Design file name for the banner.
    step : str, optional
        This file's name for the banner (default ``<name>_step.c``).

    Returns
    -------
    str
        The file's text (deterministic: same parameters, same bytes).
    """
    up = name.upper()
    out = [
        "/*",
        f" * Autogenerated by tsgyro-rt {__version__} (step format {STEP_FORMAT}) -- do not modify.",
        f" * design:      {name}" + (f" ({source})" if source else "") + f", constants from {header}",
        f" * regenerate:  tsgyro-rt synth {source or name + '.toml'} --header {header} --step {step or name + '_step.c'}",
        " *",
        " * tsg_step() of csrc/tsg_ctrl.c specialized for this design: constants folded in, zero",
        " * terms left out, root products written out, in the same arithmetic order (bit-identical",
        " * to the generic step). Build it with the core sources of csrc/ and -DTSG_SPECIALIZED_STEP;",
        " * tsg_init() then accepts only this design's parameters (TSG_STATUS_ERR_ARG otherwise), e.g.",
        f" *     static const tsg_params_t params = TSG_{up}_PARAMS_INIT;",
        " */",
        f'#include "{header}"',
        '#include "tsg_math.h"',
        "",
        "#ifdef TSG_FAST_POW",
        '#include "tsg_fastmath.h"',
        "#endif",
        "",
        "#include <stddef.h>",
        "",
        "#ifndef TSG_SPECIALIZED_STEP",
        '#error "compile with -DTSG_SPECIALIZED_STEP: csrc/tsg_ctrl.c then leaves out its generic tsg_step"',
        "#endif",
        "",
        "const tsg_params_t *tsg_specialized_params(void)",
        "{",
        "    /* the constants this step was generated for (tsg_init compares the bound parameters with them) */",
        f"    static const tsg_params_t design = TSG_{up}_PARAMS_INIT;",
        "    return &design;",
        "}",
        "",
        "tsg_status_t tsg_step(tsg_instance_t *inst, const tsg_real_t y[TSG_NY], const tsg_real_t r[TSG_NX],",
        "                      const tsg_real_t v[TSG_NX], tsg_real_t u[TSG_NU])",
        "{",
        "    tsg_status_t st = TSG_STATUS_OK;",
        "    tsg_real_t z;",
        "    tsg_real_t s;",
        "    tsg_real_t sx;",
        "    tsg_real_t sy;",
        "    tsg_real_t sxy;",
        "    tsg_real_t ey0;",
        "    tsg_real_t ey1;",
    ]
    decls, rows = _rows(params)
    for group in (("xh", 4), ("lh", 2), ("g", 4), ("f", 4), ("u", 4), ("xn", 4), ("ln", 2)):
        for i in range(group[1]):
            out.append(f"    tsg_real_t {group[0]}{i};")
    out += [f"    tsg_real_t {d};" for d in decls]
    out += [
        "",
        "    if ((inst == NULL) || (inst->params == NULL) || (y == NULL) || (r == NULL) || (v == NULL) || (u == NULL)) {",
        "        return TSG_STATUS_ERR_ARG;",
        "    }",
        "    /* finite inputs: x - x is 0 for a finite x and NaN for Inf/NaN */",
        "    z = (((((((((y[0] - y[0]) + (y[1] - y[1])) + (r[0] - r[0])) + (r[1] - r[1])) + (r[2] - r[2])) +",
        "            (r[3] - r[3])) + (v[0] - v[0])) + (v[1] - v[1])) + (v[2] - v[2])) + (v[3] - v[3]);",
        "    if (!(z == z)) {",
        "        u[0] = TSG_ZERO;",
        "        u[1] = TSG_ZERO;",
        "        u[2] = TSG_ZERO;",
        "        u[3] = TSG_ZERO;",
        "        return TSG_STATUS_ERR_INPUT;",
        "    }",
        "    xh0 = inst->xhat[0];",
        "    xh1 = inst->xhat[1];",
        "    xh2 = inst->xhat[2];",
        "    xh3 = inst->xhat[3];",
        "    lh0 = inst->lhat[0];",
        "    lh1 = inst->lhat[1];",
        "",
        "    /* switching terms: sign(s) (eta |s|^alpha + chi |s|^beta), s = r - xhat, 0 for s = 0 */",
    ]
    for j in range(4):
        out += _switching(j, params)
    out += [
        "",
        "    /* premises of the measured positions, clamped to the sector */",
        f"    sx = y[0] * y[0] * {c_number(params.inv_xmax2)};",
        f"    sy = y[1] * y[1] * {c_number(params.inv_ymax2)};",
        "    if (sx > TSG_ONE) {",
        "        sx = TSG_ONE;",
        "        st |= TSG_STATUS_CLAMP_X;",
        "    }",
        "    if (sy > TSG_ONE) {",
        "        sy = TSG_ONE;",
        "        st |= TSG_STATUS_CLAMP_Y;",
        "    }",
        "    sxy = sx * sy;",
        "    ey0 = y[0] - xh0;",
        "    ey1 = y[1] - xh1;",
        "",
        "    /* f = sum_i w_i (A_i xhat + L_i ey) + E lhat, blended as M_4 + sx Mx + sy My + sxy Mxy */",
    ]
    out += rows
    out += ["",
            "    /* u = v - f + g, limited to +-u_max; observer (forward Euler); DOB filter (exact ZOH) */"]
    out += [f"    u{j} = (v[{j}] - f{j}) + g{j};" for j in range(4)]
    out += _limits(params)
    out += [f"    xn{j} = xh{j} + ({c_number(params.h)} * (f{j} + u{j}));" for j in range(4)]
    out += [f"    ln{m} = ({c_number(params.ad)} * lh{m}) + ({c_number(params.bd)} * ey{m});" for m in range(2)]
    out += [
        "",
        "    /* finite results */",
        "    z = (((((((((u0 - u0) + (u1 - u1)) + (u2 - u2)) + (u3 - u3)) + (xn0 - xn0)) + (xn1 - xn1)) +",
        "            (xn2 - xn2)) + (xn3 - xn3)) + (ln0 - ln0)) + (ln1 - ln1);",
        "    if (!(z == z)) {",
        "        u[0] = TSG_ZERO;",
        "        u[1] = TSG_ZERO;",
        "        u[2] = TSG_ZERO;",
        "        u[3] = TSG_ZERO;",
        "        return TSG_STATUS_ERR_NUMERIC;",
        "    }",
    ]
    out += [f"    inst->xhat[{j}] = xn{j};" for j in range(4)]
    out += [f"    inst->lhat[{m}] = ln{m};" for m in range(2)]
    out += [f"    u[{j}] = u{j};" for j in range(4)]
    out += ["    return st;", "}", ""]
    return "\n".join(out)


def step_file_name(header: str | Path) -> str:
    """Default name of the generated step beside a header: ``<stem>_step.c``."""
    return f"{Path(header).stem}_step.c"
