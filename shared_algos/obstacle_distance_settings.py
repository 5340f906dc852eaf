"""The settings of the MAVLink proximity messages (shared_algos.obstacle_distance): their own
module, so that a board loads the settings table (shared_algos.params) without the binning code,
which only a MAVLink TELEM link runs."""
from shared_algos._settings import Settings, param

ORIENTATION_MODES = ("custom", "nearest45")

PARAMS = (
    param(name="min_distance_cm", unit="cm", default=0, minimum=0, maximum=65533,
          section="MAVLink OBSTACLE_DISTANCE", disabled_by=0,
          help="min_distance sent; 0 = the smallest min_cm of the sonar layout."),
    param(name="max_distance_cm", unit="cm", default=0, minimum=0, maximum=65533,
          section="MAVLink OBSTACLE_DISTANCE", disabled_by=0,
          help="max_distance sent (free bins carry max_distance + 1); 0 = the largest max_cm of the layout."),
    param(name="orientation_mode", unit="", default="custom", choices=ORIENTATION_MODES,
          section="MAVLink DISTANCE_SENSOR", disabled_by=None,
          help="DISTANCE_SENSOR orientation of a sonar between the 45 deg steps: 'custom' = "
               "MAV_SENSOR_ROTATION_CUSTOM with its exact yaw as a quaternion (PX4, ground stations); "
               "'nearest45' = the nearest YAW_0..YAW_315 (ArduPilot reads only those)."),
)


class ObstacleDistanceSettings(Settings):
    GROUP = "obstacle_distance"
    PARAMS = PARAMS

    def check(self):
        lo = self.min_distance_cm
        hi = self.max_distance_cm
        if lo and hi and lo >= hi:
            raise ValueError("setting obstacle_distance.min_distance_cm=%d must be below "
                             "obstacle_distance.max_distance_cm=%d" % (lo, hi))
