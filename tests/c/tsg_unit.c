/**
 * @file tsg_unit.c
 * @brief C unit tests of the core's argument, fault, clamp and saturation paths.
 *
 * Prints one line per failed check and "N passed, N failed"; exit code 0 when all pass.
 * Built by tests/test_firmware.py (and `make coverage`) with the core and paper_case1.h.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "paper_case1.h"
#include "tsg_ctrl.h"

static unsigned passed;
static unsigned failed;

static void check(int ok, const char *what)
{
    if (ok) {
        ++passed;
    } else {
        ++failed;
        printf("FAILED: %s\n", what);
    }
}

static const tsg_params_t base = TSG_PAPER_CASE1_PARAMS_INIT;

static tsg_status_t init_with(void (*edit)(tsg_params_t *))
{
    tsg_params_t p = base;
    tsg_instance_t inst;
    edit(&p);
    return tsg_init(&inst, &p);
}

static void bad_a(tsg_params_t *p) { p->A[1][2][3] = (tsg_real_t)NAN; }
static void bad_l(tsg_params_t *p) { p->L[3][3][1] = (tsg_real_t)INFINITY; }
static void bad_alpha_hi(tsg_params_t *p) { p->alpha[2] = TSG_R(1.0); }
static void bad_alpha_lo(tsg_params_t *p) { p->alpha[0] = TSG_R(0.0); }
static void bad_beta(tsg_params_t *p) { p->beta[1] = TSG_R(1.0); }
static void bad_ad_hi(tsg_params_t *p) { p->ad = TSG_R(1.5); }
static void bad_ad_lo(tsg_params_t *p) { p->ad = TSG_R(-0.1); }
static void bad_h(tsg_params_t *p) { p->h = TSG_R(0.0); }
static void bad_ix(tsg_params_t *p) { p->inv_xmax2 = TSG_R(0.0); }
static void bad_iy(tsg_params_t *p) { p->inv_ymax2 = TSG_R(-1.0); }
static void bad_umax(tsg_params_t *p) { p->u_max[3] = TSG_R(-1.0); }
static void bad_eta(tsg_params_t *p) { p->eta[0] = (tsg_real_t)NAN; }
static void nan_chi(tsg_params_t *p) { p->chi[3] = (tsg_real_t)NAN; }
static void nan_alpha(tsg_params_t *p) { p->alpha[1] = (tsg_real_t)NAN; }
static void nan_beta(tsg_params_t *p) { p->beta[2] = (tsg_real_t)NAN; }
static void nan_ix(tsg_params_t *p) { p->inv_xmax2 = (tsg_real_t)NAN; }
static void nan_iy(tsg_params_t *p) { p->inv_ymax2 = (tsg_real_t)INFINITY; }
static void nan_ad(tsg_params_t *p) { p->ad = (tsg_real_t)NAN; }
static void nan_bd(tsg_params_t *p) { p->bd = (tsg_real_t)INFINITY; }
static void nan_h(tsg_params_t *p) { p->h = (tsg_real_t)NAN; }
static void nan_umax(tsg_params_t *p) { p->u_max[0] = (tsg_real_t)NAN; }
static void good(tsg_params_t *p) { (void)p; }
static void bad_actuation(tsg_params_t *p) { p->actuation = 2u; }
static void nan_lam(tsg_params_t *p) { p->lam[1] = (tsg_real_t)NAN; }
static void paper_lam(tsg_params_t *p) { p->lam[0] = TSG_R(-3.0); } /* not used in paper mode */
static void bad_dob(tsg_params_t *p) { p->dob_method = 2u; }
static void nan_m(tsg_params_t *p) { p->M[3][1][0] = (tsg_real_t)NAN; }
static void to_augmented(tsg_params_t *p) { p->dob_method = TSG_DOB_AUGMENTED; p->M[0][0][0] = TSG_R(1e6); }

/* the force law on case 1's observer: lambda 50, the paper's entries 3 and 4 as x and y */
static void to_force(tsg_params_t *p)
{
    p->actuation = TSG_ACTUATION_FORCE;
    p->lam[0] = TSG_R(50.0);
    p->lam[1] = TSG_R(50.0);
    p->eta[0] = TSG_R(20.0);
    p->eta[1] = TSG_R(30.0);
    p->chi[0] = TSG_R(15.0);
    p->chi[1] = TSG_R(20.0);
    p->alpha[0] = TSG_R(0.75);
    p->alpha[1] = TSG_R(0.875);
    p->beta[0] = TSG_R(1.25);
    p->beta[1] = TSG_R(1.5);
    p->eta[2] = TSG_R(0.0);
    p->eta[3] = TSG_R(0.0);
    p->chi[2] = TSG_R(0.0);
    p->chi[3] = TSG_R(0.0);
    p->alpha[2] = TSG_R(0.0); /* entries 2, 3 are not used (nor checked) in force mode */
    p->alpha[3] = TSG_R(0.0);
    p->beta[2] = TSG_R(0.0);
    p->beta[3] = TSG_R(0.0);
    p->u_max[2] = TSG_R(-1.0);
}
static void force_lam0(tsg_params_t *p) { to_force(p); p->lam[0] = TSG_R(0.0); }
static void force_lam1(tsg_params_t *p) { to_force(p); p->lam[1] = TSG_R(-1.0); }
static void force_alpha(tsg_params_t *p) { to_force(p); p->alpha[1] = TSG_R(1.0); }
static void force_umax(tsg_params_t *p) { to_force(p); p->u_max[1] = TSG_R(-1.0); }

static int same_state(const tsg_instance_t *a, const tsg_instance_t *b)
{
    return memcmp(a->xhat, b->xhat, sizeof a->xhat) == 0 && memcmp(a->lhat, b->lhat, sizeof a->lhat) == 0;
}

int main(void)
{
    tsg_instance_t inst;
    tsg_instance_t before;
    tsg_params_t sat = base;
    tsg_real_t y[2] = {TSG_R(0.01), TSG_R(-0.02)};
    tsg_real_t r[4] = {TSG_R(0.1), TSG_R(0.2), TSG_R(0.3), TSG_R(0.4)};
    tsg_real_t v[4] = {TSG_R(1.0), TSG_R(2.0), TSG_R(3.0), TSG_R(4.0)};
    tsg_real_t u[4];
    tsg_real_t x0[4] = {TSG_R(0.1), TSG_R(0.2), TSG_R(0.3), TSG_R(0.4)};
    int j;
    int k;

    /* init: arguments and parameter checks */
    check(tsg_init(NULL, &base) == TSG_STATUS_ERR_ARG, "init NULL instance");
    check(tsg_init(&inst, NULL) == TSG_STATUS_ERR_ARG, "init NULL params");
    check(init_with(good) == TSG_STATUS_OK, "init good params");
    check(init_with(bad_a) == TSG_STATUS_ERR_ARG, "init NaN in A");
    check(init_with(bad_l) == TSG_STATUS_ERR_ARG, "init Inf in L");
    check(init_with(bad_alpha_hi) == TSG_STATUS_ERR_ARG, "init alpha = 1");
    check(init_with(bad_alpha_lo) == TSG_STATUS_ERR_ARG, "init alpha = 0");
    check(init_with(bad_beta) == TSG_STATUS_ERR_ARG, "init beta = 1");
    check(init_with(bad_ad_hi) == TSG_STATUS_ERR_ARG, "init ad > 1");
    check(init_with(bad_ad_lo) == TSG_STATUS_ERR_ARG, "init ad < 0");
    check(init_with(bad_h) == TSG_STATUS_ERR_ARG, "init h = 0");
    check(init_with(bad_ix) == TSG_STATUS_ERR_ARG, "init 1/xmax^2 = 0");
    check(init_with(bad_iy) == TSG_STATUS_ERR_ARG, "init 1/ymax^2 < 0");
    check(init_with(bad_umax) == TSG_STATUS_ERR_ARG, "init u_max < 0");
    check(init_with(bad_eta) == TSG_STATUS_ERR_ARG, "init NaN eta");
    check(init_with(nan_chi) == TSG_STATUS_ERR_ARG, "init NaN chi");
    check(init_with(nan_alpha) == TSG_STATUS_ERR_ARG, "init NaN alpha");
    check(init_with(nan_beta) == TSG_STATUS_ERR_ARG, "init NaN beta");
    check(init_with(nan_ix) == TSG_STATUS_ERR_ARG, "init NaN 1/xmax^2");
    check(init_with(nan_iy) == TSG_STATUS_ERR_ARG, "init Inf 1/ymax^2");
    check(init_with(nan_ad) == TSG_STATUS_ERR_ARG, "init NaN ad");
    check(init_with(nan_bd) == TSG_STATUS_ERR_ARG, "init Inf bd");
    check(init_with(nan_h) == TSG_STATUS_ERR_ARG, "init NaN h");
    check(init_with(nan_umax) == TSG_STATUS_ERR_ARG, "init NaN u_max");
    check(init_with(bad_actuation) == TSG_STATUS_ERR_ARG, "init unknown actuation");
    check(init_with(nan_lam) == TSG_STATUS_ERR_ARG, "init NaN lam");
    check(init_with(paper_lam) == TSG_STATUS_OK, "init paper mode ignores lam");
    check(init_with(bad_dob) == TSG_STATUS_ERR_ARG, "init unknown dob_method");
    check(init_with(nan_m) == TSG_STATUS_ERR_ARG, "init NaN M");
    check(init_with(to_augmented) == TSG_STATUS_OK, "init augmented DOB");
    check(init_with(to_force) == TSG_STATUS_OK, "init force mode");
    check(init_with(force_lam0) == TSG_STATUS_ERR_ARG, "init force lam[0] = 0");
    check(init_with(force_lam1) == TSG_STATUS_ERR_ARG, "init force lam[1] < 0");
    check(init_with(force_alpha) == TSG_STATUS_ERR_ARG, "init force alpha[1] = 1");
    check(init_with(force_umax) == TSG_STATUS_ERR_ARG, "init force u_max[1] < 0");

    /* a failed init leaves the instance unusable */
    {
        tsg_params_t p = base;
        bad_h(&p);
        (void)tsg_init(&inst, &p);
        for (j = 0; j < 4; ++j) {
            u[j] = TSG_R(7.0);
        }
        check(tsg_step(&inst, y, r, v, u) == TSG_STATUS_ERR_ARG, "step after failed init");
        check(u[0] == TSG_R(7.0) && u[3] == TSG_R(7.0), "step after failed init writes nothing, not even u");
        check(tsg_reset(&inst, NULL) == TSG_STATUS_ERR_ARG, "reset after failed init");
    }

    /* reset */
    check(tsg_init(&inst, &base) == TSG_STATUS_OK, "init");
    check(tsg_reset(NULL, NULL) == TSG_STATUS_ERR_ARG, "reset NULL");
    check(tsg_reset(&inst, x0) == TSG_STATUS_OK && inst.xhat[3] == x0[3] && inst.lhat[0] == TSG_R(0),
          "reset sets xhat, clears lhat");
    x0[2] = (tsg_real_t)NAN;
    before = inst;
    check(tsg_reset(&inst, x0) == TSG_STATUS_ERR_INPUT && same_state(&inst, &before), "reset NaN keeps state");
    x0[2] = TSG_R(0.3);

    /* step: NULL arguments */
    check(tsg_step(NULL, y, r, v, u) == TSG_STATUS_ERR_ARG, "step NULL inst");
    for (k = 0; k < 3; ++k) {
        for (j = 0; j < 4; ++j) {
            u[j] = TSG_R(7.0);
        }
        before = inst;
        check(tsg_step(&inst, k == 0 ? NULL : y, k == 1 ? NULL : r, k == 2 ? NULL : v, u) == TSG_STATUS_ERR_ARG &&
                  same_state(&inst, &before),
              "step NULL y, r or v: ERR_ARG, state unchanged");
        check(u[0] == TSG_R(0) && u[1] == TSG_R(0) && u[2] == TSG_R(0) && u[3] == TSG_R(0),
              "step NULL y, r or v on a bound instance: u = 0");
    }
    check(tsg_step(&inst, y, r, v, NULL) == TSG_STATUS_ERR_ARG, "step NULL u");

    /* a clean step, then non-finite inputs in every argument */
    check(tsg_step(&inst, y, r, v, u) == TSG_STATUS_OK, "clean step");
    for (k = 0; k < 3; ++k) {
        tsg_real_t yy[2];
        tsg_real_t rr[4];
        tsg_real_t vv[4];
        memcpy(yy, y, sizeof yy);
        memcpy(rr, r, sizeof rr);
        memcpy(vv, v, sizeof vv);
        if (k == 0) {
            yy[1] = (tsg_real_t)NAN;
        } else if (k == 1) {
            rr[3] = (tsg_real_t)INFINITY;
        } else {
            vv[0] = -(tsg_real_t)INFINITY;
        }
        before = inst;
        u[0] = TSG_R(7.0);
        check(tsg_step(&inst, yy, rr, vv, u) == TSG_STATUS_ERR_INPUT && same_state(&inst, &before) &&
                  u[0] == TSG_R(0) && u[3] == TSG_R(0),
              "non-finite input: error, u = 0, state held");
    }

    /* a non-finite result: a finite but huge measurement overflows */
    {
        tsg_real_t big[2];
#ifdef TSG_USE_FLOAT
        big[0] = TSG_R(1e37);
#else
        big[0] = TSG_R(1e307);
#endif
        big[1] = TSG_R(0.0);
        before = inst;
        check((tsg_step(&inst, big, r, v, u) & TSG_STATUS_ERR_NUMERIC) != 0u && same_state(&inst, &before) &&
                  u[1] == TSG_R(0),
              "overflow: numeric error, u = 0, state held");
    }

    /* only the DOB update overflows: bd * (y - xhat) */
    {
        tsg_real_t big[2];
        check(tsg_reset(&inst, NULL) == TSG_STATUS_OK, "reset");
#ifdef TSG_USE_FLOAT
        big[0] = TSG_R(1e34);
#else
        big[0] = TSG_R(1e304);
#endif
        big[1] = TSG_R(0.0);
        before = inst;
        check((tsg_step(&inst, big, r, v, u) & TSG_STATUS_ERR_NUMERIC) != 0u && same_state(&inst, &before),
              "DOB overflow: numeric error, state held");
    }

    /* clamping of the premises */
    {
        tsg_real_t yx[2] = {TSG_R(10.5), TSG_R(0.0)};
        tsg_real_t yy[2] = {TSG_R(0.0), TSG_R(-10.5)};
        check(tsg_step(&inst, yx, r, v, u) == TSG_STATUS_CLAMP_X, "clamp x");
        check(tsg_step(&inst, yy, r, v, u) == TSG_STATUS_CLAMP_Y, "clamp y");
    }

    /* s exactly 0 in every component: the switching terms vanish, u = v - f */
    check(tsg_reset(&inst, x0) == TSG_STATUS_OK, "reset");
    {
        tsg_real_t rr[4];
        memcpy(rr, x0, sizeof rr);
        check(tsg_step(&inst, y, rr, v, u) == TSG_STATUS_OK, "s = 0 step");
    }

    /* saturation: both signs, and a disabled limit */
    sat.u_max[0] = TSG_R(0.5);
    sat.u_max[1] = TSG_R(0.0);
    sat.u_max[2] = TSG_R(1.0);
    sat.u_max[3] = TSG_R(1e30);
    check(tsg_init(&inst, &sat) == TSG_STATUS_OK, "init with limits");
    {
        tsg_real_t vp[4] = {TSG_R(100.0), TSG_R(100.0), TSG_R(-1e4), TSG_R(0.0)};
        tsg_status_t st = tsg_step(&inst, y, r, vp, u);
        check((st & TSG_STATUS_SATURATED) != 0u && u[0] == TSG_R(0.5) && u[2] == TSG_R(-1.0), "saturation +-");
        check(u[1] > TSG_R(1.0), "u_max = 0 disables the limit");
        for (j = 0; j < 4; ++j) {
            check(isfinite(u[j]) != 0, "saturated outputs finite");
        }
    }

    /* every exponent path of the switching terms: products of roots (1..3 roots, with and
     * without |s| factors), exponents needing more than 4 factors, >= 4, not multiples of 1/8 */
    {
        static const tsg_real_t al[4] = {TSG_R(0.8), TSG_R(0.875), TSG_R(0.5), TSG_R(0.125)};
        static const tsg_real_t be[4] = {TSG_R(3.875), TSG_R(4.5), TSG_R(2.0), TSG_R(1.4)};
        tsg_params_t pe = base;
        tsg_real_t rr[4] = {TSG_R(0.3), TSG_R(-0.2), TSG_R(2.0), TSG_R(-3.0)};
        for (j = 0; j < 4; ++j) {
            pe.alpha[j] = al[j];
            pe.beta[j] = be[j];
        }
        check(tsg_init(&inst, &pe) == TSG_STATUS_OK, "init with other exponents");
        for (k = 0; k < 3; ++k) {
            check(tsg_step(&inst, y, rr, v, u) == TSG_STATUS_OK, "step with other exponents");
            for (j = 0; j < 4; ++j) {
                check(isfinite(u[j]) != 0, "finite u with other exponents");
            }
        }
        pe.beta[1] = TSG_R(1.75);
        pe.alpha[1] = TSG_R(0.25);
        pe.beta[0] = TSG_R(3.5);
        pe.beta[2] = TSG_R(3.375);
        check(tsg_init(&inst, &pe) == TSG_STATUS_OK && tsg_step(&inst, y, rr, v, u) == TSG_STATUS_OK,
              "exponents 0.25, 1.75, 3.5, 3.375");
    }

    /* force mode: two inputs written, never u[2], u[3]; the fault paths zero the two */
    {
        tsg_params_t pf = base;
        tsg_real_t yy[2] = {TSG_R(0.01), (tsg_real_t)NAN};
        tsg_real_t vp[4] = {TSG_R(100.0), TSG_R(100.0), TSG_R(-1e4), TSG_R(1e4)};
        tsg_real_t hr[4] = {TSG_R(0.0), TSG_R(0.0), TSG_R(0.0), TSG_R(0.0)};
        tsg_status_t st;
        to_force(&pf);
        pf.u_max[2] = TSG_R(0.0);
        check(tsg_init(&inst, &pf) == TSG_STATUS_OK && tsg_reset(&inst, x0) == TSG_STATUS_OK, "force init");
        for (j = 0; j < 4; ++j) {
            u[j] = TSG_R(7.0);
        }
        before = inst;
        check(tsg_step(&inst, y, r, v, u) == TSG_STATUS_OK && u[0] != TSG_R(7.0) && u[1] != TSG_R(7.0) &&
                  u[2] == TSG_R(7.0) && u[3] == TSG_R(7.0),
              "force step writes u[0], u[1] only");
        check(inst.xhat[0] != before.xhat[0] && inst.xhat[2] != before.xhat[2], "force step advances xhat");
        check(tsg_step(&inst, yy, r, v, u) == TSG_STATUS_ERR_INPUT && u[0] == TSG_R(0) && u[1] == TSG_R(0) &&
                  u[2] == TSG_R(7.0) && u[3] == TSG_R(7.0),
              "force non-finite input: u = 0 on the two inputs");
        u[0] = TSG_R(7.0);
        check(tsg_step(&inst, NULL, r, v, u) == TSG_STATUS_ERR_ARG && u[0] == TSG_R(0) && u[2] == TSG_R(7.0),
              "force NULL y: u = 0 on the two inputs");
#ifdef TSG_USE_FLOAT
        hr[0] = TSG_R(1e37);
#else
        hr[0] = TSG_R(1e307);
#endif
        hr[2] = hr[0];
        before = inst;
        u[0] = TSG_R(7.0);
        check((tsg_step(&inst, y, hr, v, u) & TSG_STATUS_ERR_NUMERIC) != 0u && same_state(&inst, &before) &&
                  u[0] == TSG_R(0) && u[2] == TSG_R(7.0),
              "force overflow: numeric error, u = 0 on the two inputs, state held");
        pf.u_max[0] = TSG_R(0.5);
        pf.u_max[1] = TSG_R(1.0);
        check(tsg_init(&inst, &pf) == TSG_STATUS_OK, "force init with limits");
        st = tsg_step(&inst, y, r, vp, u);
        check((st & TSG_STATUS_SATURATED) != 0u && u[0] == TSG_R(-0.5) && u[1] == TSG_R(1.0) && u[2] == TSG_R(7.0),
              "force saturation +-, u[2] untouched");
    }

    /* augmented DOB: dhat+ = dhat + h M(w) ey (rule 4 at y = 0: M_4), xhat as in the paper mode */
    {
        tsg_params_t pa = base;
        tsg_params_t pp = base;
        tsg_instance_t ip;
        tsg_real_t y0[2] = {TSG_R(0.0), TSG_R(0.0)};
        tsg_real_t xa[4] = {TSG_R(0.002), TSG_R(-0.004), TSG_R(0.0), TSG_R(0.0)};
        tsg_real_t up[4];
        int i;
        for (i = 0; i < TSG_NR; ++i) {
            pa.M[i][0][0] = TSG_R(1e6);
            pa.M[i][0][1] = TSG_R(0.0);
            pa.M[i][1][0] = TSG_R(0.0);
            pa.M[i][1][1] = TSG_R(2e6);
        }
        pa.dob_method = TSG_DOB_AUGMENTED;
        check(tsg_init(&inst, &pa) == TSG_STATUS_OK && tsg_reset(&inst, xa) == TSG_STATUS_OK, "augmented init");
        check(tsg_init(&ip, &pp) == TSG_STATUS_OK && tsg_reset(&ip, xa) == TSG_STATUS_OK, "paper init");
        check(tsg_step(&inst, y0, r, v, u) == TSG_STATUS_OK && tsg_step(&ip, y0, r, v, up) == TSG_STATUS_OK,
              "augmented and paper steps");
        check(inst.lhat[0] == pa.h * (TSG_R(1e6) * (y0[0] - xa[0])) &&
                  inst.lhat[1] == pa.h * (TSG_R(2e6) * (y0[1] - xa[1])),
              "augmented step: dhat = h M ey");
        check(inst.xhat[0] == ip.xhat[0] && inst.xhat[3] == ip.xhat[3] && u[0] == up[0] && u[3] == up[3],
              "augmented step: xhat and u as in the paper mode at dhat = 0");
    }

    printf("%u passed, %u failed\n", passed, failed);
    return failed == 0u ? 0 : 1;
}
