/* The floor of a steady step: what any step must do when no constraint is active.
 *
 * The least work that answers an unconstrained step of an exported bank: the error state
 * e = x - x_ref, the controller's unconstrained plan V = K e (3 NB x 6 multiply-adds) and
 * the proof that it holds every row: the NV simple bounds and the NI rotor rows on each of
 * the NB moves (NI x 3 multiply-adds per move) against their bounds. No selection, no
 * angle wrapping, no soft switch, no fallback, no status: a lower bound, not a controller.
 *
 * It is built in place of an export's PREFIX.c, with the export's PREFIX.h and
 * PREFIX_data.c (the same constants), so the harness counts it like the real step
 * (benchmarks/bench_mcu.py). Compile with -DFLOOR_PREFIX=<prefix>.
 */
#define FLOOR_CAT_(a, b) a##b
#define FLOOR_CAT(a, b) FLOOR_CAT_(a, b)
#define FLOOR_STR_(a) #a
#define FLOOR_STR(a) FLOOR_STR_(a)
#define F(name) FLOOR_CAT(FLOOR_PREFIX, FLOOR_CAT(_, name))
#include FLOOR_STR(FLOOR_PREFIX.h)
#include FLOOR_STR(FLOOR_CAT(FLOOR_PREFIX, _data.h))

typedef F(real) real;

void F(default_settings)(F(settings) *settings) { (void)settings; }

int F(init)(F(workspace) *ws, const F(settings) *settings)
{
    (void)settings;
    ws->grid_point = 0;
    return 0;
}

void F(step_thrust)(F(workspace) *ws, const real x[6], const real x_ref[6], real thrust, F(result) *res)
{
    const int c = 0;
    const real *K = F(K)[c];
    real e[6], V[3 * FLOOR_NB], acc;
    int i, j, b, r, free = 1;
    (void)thrust;
    for (i = 0; i < 6; i++) e[i] = x[i] - x_ref[i];
    for (i = 0; i < 3 * FLOOR_NB; i++) {  /* V = K e */
        acc = 0;
        for (j = 0; j < 6; j++) acc += K[i * 6 + j] * e[j];
        V[i] = acc;
        free &= V[i] >= F(u_min)[i % 3] && V[i] <= F(u_max)[i % 3];
    }
    for (b = 0; b < FLOOR_NB; b++)  /* the rotor rows on every move */
        for (r = 0; r < FLOOR_NI; r++) {
            acc = F(in_rows)[r][0] * V[3 * b] + F(in_rows)[r][1] * V[3 * b + 1] + F(in_rows)[r][2] * V[3 * b + 2];
            free &= acc >= F(in_lo)[r] && acc <= F(in_hi)[r];
        }
    for (i = 0; i < 3; i++) res->u[i] = V[i];
    res->controller = c;
    res->status = free ? 0 : 1;
    res->iterations = 0;
    ws->grid_point = free;
}

void F(step)(F(workspace) *ws, const real x[6], const real x_ref[6], F(result) *res)
{
    F(step_thrust)(ws, x, x_ref, 0, res);
}
