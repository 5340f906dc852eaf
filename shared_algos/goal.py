"""The goal keeper (the goal from home and its status, no plan), the planner's record (Plan) and
the steer-along-the-plan rule. shared_algos.planner holds the wavefront and the GOAL message's
checks (set_goal, fill_goal_state); both load with the first goal, so a board never given one
keeps them out of its heap.

    g = GoalKeeper(settings)   # or planner.Planner (a GoalKeeper that plans)
    g.set_goal(north_cm, east_cm, radius_cm); g.step(grid, x_cm, y_cm)   # g.plan: the record
"""
from shared_algos._compat import const
from shared_algos.protocol import GOAL_NONE, GOAL_ACTIVE
from shared_algos.trig import angle_diff_cdeg

DIRECTION_NONE = const(-1)

from shared_algos.planner_settings import PlannerSettings  # noqa: E402,F401


class Plan:
    """The planner's record (shared_algos.records' style), made with the first goal."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.status = GOAL_NONE               # protocol GOAL_*
        self.direction_cdeg = DIRECTION_NONE  # the plan's direction, cdeg 0..35999, while GOAL_ACTIVE
        self.steering = False                 # the plan leads away from the pilot's intent: steer along it


class GoalKeeper:
    """The goal (north_cm, east_cm, radius_cm from home; has_goal) and its status (GOAL_*); no
    plan: step() reports the goal held, with no direction."""

    def __init__(self, settings=None):
        self.settings = settings if settings is not None else PlannerSettings()
        self.plan = Plan()        # its record (the pipeline reads it), made with the keeper
        self.reset()

    def reset(self):
        self.plan.reset()
        self.has_goal = False
        self.north_cm = 0
        self.east_cm = 0
        self.radius_cm = 0
        self.status = GOAL_NONE
        self.direction_cdeg = DIRECTION_NONE

    def set_goal(self, north_cm, east_cm, radius_cm):
        self.has_goal = True
        self.north_cm = north_cm
        self.east_cm = east_cm
        self.radius_cm = radius_cm
        self.status = GOAL_ACTIVE
        self.direction_cdeg = DIRECTION_NONE

    def clear_goal(self):
        self.has_goal = False
        self.status = GOAL_NONE
        self.direction_cdeg = DIRECTION_NONE

    def arrived(self, x_cm, y_cm):
        """The vehicle at (x_cm, y_cm) is within the goal's radius (|dn|, |de| first: no big ints)."""
        r = self.radius_cm
        dn = self.north_cm - x_cm
        de = self.east_cm - y_cm
        if dn > r or dn < -r or de > r or de < -r:
            return False
        return dn * dn + de * de <= r * r

    def step(self, grid, x_cm, y_cm, plan):
        plan.status = self.status if self.has_goal else GOAL_NONE
        plan.direction_cdeg = DIRECTION_NONE

    def update(self, pl):
        """The pipeline ``pl``'s plan stage: step, then whether to steer along the plan; returns
        the record."""
        plan = self.plan
        pos = pl.pos
        self.step(pl.grid, pos.x_cm, pos.y_cm, plan)
        plan.steering = self.steering(plan.direction_cdeg, pl._target_cdeg(), plan.steering)
        return plan

    def steering(self, plan_cdeg, intent_cdeg, was_steering):
        """Steer along the plan instead of the pilot's intent (never without a plan)."""
        return steering(plan_cdeg, intent_cdeg, was_steering, self.settings) if plan_cdeg >= 0 else False


def steering(plan_cdeg, intent_cdeg, was_steering, settings):
    """The plan leads away from the pilot's intent by more than steer_above_deg (or, while it did,
    still by more than steer_below_deg)."""
    if plan_cdeg < 0:
        return False
    diff = angle_diff_cdeg(plan_cdeg, intent_cdeg)
    limit = settings.steer_below_deg if was_steering else settings.steer_above_deg
    return diff > limit * 100
