"""The settings of the cascaded PID (shared_algos.pid): their own module, so that a board, which
carries the whole settings table (shared_algos.params) but runs no PID (the autopilot does),
loads the table without the controller's code."""
from shared_algos._settings import Settings, param

PARAMS = (
    param(name="rp_angle_p", unit="1/s", default=5.0, minimum=0.0, maximum=20.0,
          section="3.1.3 fig. 3.4", disabled_by=None,
          help="Roll/pitch angle loop P: rad/s of rate setpoint per rad of angle error."),
    param(name="rp_rate_max_dps", unit="deg/s", default=220.0, minimum=10.0, maximum=2000.0,
          section="project (PX4 MC_ROLLRATE_MAX)", disabled_by=None,
          help="Roll/pitch rate setpoint limit (angle loop output)."),
    param(name="rp_rate_p", unit="1/(rad/s)", default=0.15, minimum=0.0, maximum=5.0,
          section="3.1.3 eq. 3.23", disabled_by=None,
          help="Roll/pitch rate loop P: normalised torque per rad/s of rate error."),
    param(name="rp_rate_i", unit="1/rad", default=0.2, minimum=0.0, maximum=5.0,
          section="3.1.3 eq. 3.23", disabled_by=0.0,
          help="Roll/pitch rate loop I: normalised torque per rad of integrated rate error."),
    param(name="rp_rate_d", unit="s/rad", default=0.003, minimum=0.0, maximum=0.5,
          section="3.1.3 eq. 3.23", disabled_by=0.0,
          help="Roll/pitch rate loop D (on measurement): normalised torque per rad/s^2."),
    param(name="rp_rate_i_limit", unit="1", default=0.3, minimum=0.0, maximum=1.0,
          section="project (PX4 MC_RR_INT_LIM)", disabled_by=0.0,
          help="Roll/pitch rate loop |I term| limit, normalised torque."),
    param(name="rp_out_max", unit="1", default=1.0, minimum=0.01, maximum=1.0,
          section="project", disabled_by=None,
          help="Roll/pitch rate loop output limit, normalised torque (1 = full)."),
    param(name="yaw_angle_p", unit="1/s", default=2.8, minimum=0.0, maximum=20.0,
          section="3.1.3 fig. 3.4", disabled_by=None,
          help="Yaw (heading) angle loop P: rad/s per rad of heading error (error wrapped to +-pi)."),
    param(name="yaw_rate_max_dps", unit="deg/s", default=200.0, minimum=10.0, maximum=2000.0,
          section="project (PX4 MC_YAWRATE_MAX)", disabled_by=None,
          help="Yaw rate setpoint limit."),
    param(name="yaw_rate_p", unit="1/(rad/s)", default=0.2, minimum=0.0, maximum=5.0,
          section="3.1.3 eq. 3.23", disabled_by=None,
          help="Yaw rate loop P: normalised torque per rad/s."),
    param(name="yaw_rate_i", unit="1/rad", default=0.1, minimum=0.0, maximum=5.0,
          section="3.1.3 eq. 3.23", disabled_by=0.0,
          help="Yaw rate loop I."),
    param(name="yaw_rate_d", unit="s/rad", default=0.0, minimum=0.0, maximum=0.5,
          section="3.1.3 eq. 3.23", disabled_by=0.0,
          help="Yaw rate loop D (on measurement)."),
    param(name="yaw_rate_i_limit", unit="1", default=0.3, minimum=0.0, maximum=1.0,
          section="project (PX4 MC_YR_INT_LIM)", disabled_by=0.0,
          help="Yaw rate loop |I term| limit, normalised torque."),
    param(name="yaw_out_max", unit="1", default=0.6, minimum=0.01, maximum=1.0,
          section="project", disabled_by=None,
          help="Yaw output limit, normalised torque (kept below 1 so yaw cannot starve roll/pitch)."),
)


class PidSettings(Settings):
    GROUP = "pid"
    PARAMS = PARAMS
