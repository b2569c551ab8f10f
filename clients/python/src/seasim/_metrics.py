"""The metric names of a run, generated from the server's wire types (`seasim_api::METRIC_KEYS`).

Do not edit: `SEASIM_BLESS=1 cargo test -p seasim-api --test python_names` writes this file.
"""

#: The metrics of a run, in the server's column order (a sweep's table can be sorted by any).
METRIC_KEYS: tuple[str, ...] = (
    "max_abs_error_rad",
    "max_abs_error_after_transient_rad",
    "rms_error_rad",
    "iae_rad_s",
    "ise_rad2_s",
    "itae_rad_s2",
    "settling_time_s",
    "overshoot_rad",
    "overshoot_ratio",
    "max_rel_error_after_transient",
    "peak_abs_delta_m",
    "peak_abs_u_eq_m_s2",
    "rms_u_eq_m_s2",
    "total_variation_u_eq_m_s2",
    "window_s",
    "peak_abs_v_in_v",
    "rms_v_in_v",
    "peak_abs_current_a",
    "rms_current_a",
    "steps",
    "rhs_evals",
)

#: The metrics only a run on the electromechanical plant has (its voltage and current).
MOTOR_METRIC_KEYS: frozenset[str] = frozenset(
    {"peak_abs_v_in_v", "rms_v_in_v", "peak_abs_current_a", "rms_current_a"}
)
