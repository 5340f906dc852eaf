"""The planner's board settings (docs/parameters.md): the wavefront (shared_algos.planner) and the
goal keeper (shared_algos.goal) are loaded only when a goal arrives."""
from shared_algos._settings import Settings, param

PARAMS = (
    param(name="enabled", unit="bool", default=False, section="project (wavefront)", disabled_by=False,
          help="With a goal, a wavefront over the grid leads the VFH's target; off = the pilot's intent."),
)


class PlannerSettings(Settings):
    GROUP = "planner"
    PARAMS = PARAMS
