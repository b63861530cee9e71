#include "wrsm.h" /* driveobs codegen wrsm --what monitor --config wrsm.toml --out build */
int main(void)
{
    wrsm_monitor_config cfg; /* const during the updates: one build serves many drives */
    wrsm_monitor_state st;   /* the caller's memory: no malloc, no global state */
    const double x_hat[5] = {2.0, 15.0, 4.0, 0.0, 0.0}, y[3] = {2.0, 15.0, 4.0}, u[3] = {0.02, 0.15, 26.0};
    if (wrsm_monitor_default_config(&cfg) != wrsm_monitor_ok) return 1; /* or fill cfg, then _prepare */
    wrsm_monitor_init(&cfg, &st);
    /* every sample, next to the EKF: 0 lowered, 1 "observability not guaranteed", 2 undefined */
    return wrsm_monitor_update(&cfg, &st, x_hat, y, u) == 1 ? 0 : 2; /* standstill, constant currents: 1 */
}
