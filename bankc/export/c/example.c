/* example.c -- fly a bank from C. Build: cc -std=c99 -O2 -o example example.c bkc*.c -lm */
#include <stdio.h>
#include "bkc.h"

static bkc_workspace ws;  /* the controller's memory: static, not on the stack */

int main(void)
{
    bkc_settings settings;
    bkc_result res;
    bkc_real x[6] = {0.05, -0.03, 0.10, 0.0, 0.0, 0.0};   /* roll, pitch, yaw (rad), p, q, r (rad/s) */
    const bkc_real x_ref[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};  /* level, rates 0 */
    const bkc_real thrust = (bkc_real)BKC_HOVER_THRUST;   /* N: the collective the mixer gets */
    int k, code;
    bkc_default_settings(&settings);   /* the bank's lambda, mode, hysteresis; the solver's tolerances */
    code = bkc_init(&ws, &settings);   /* checks the bank data's CRC-32 and every setting */
    if (code != BKC_INIT_OK) {
        printf("init: %s\n", bkc_init_name(code));
        return 1;
    }
    for (k = 0; k < 5; k++) {
        bkc_step_thrust(&ws, x, x_ref, thrust, &res);   /* never fails: res.status says what happened */
        printf("step %d: u = %+.9f %+.9f %+.9f N*m, controller %d, %s\n", k, (double)res.u[0],
               (double)res.u[1], (double)res.u[2], res.controller, bkc_status_name(res.status));
        x[0] *= (bkc_real)0.9;                    /* stand-in for the estimator's next state */
        x[3] = (bkc_real)-0.5 * x[0];
    }
    return 0;
}
