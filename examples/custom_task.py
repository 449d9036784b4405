"""Give a scenario your own task: a stop condition through the task hooks (dm_control's split).

A task says what the scenario asks of the robot; the closed loop calls its hooks every control
tick: ``before_step(k, t, robot, sensors)`` after the readings, ``reference(...)`` for the
controller's window, ``after_step(k, t, robot)`` after the simulated period and
``get_termination(k, t, robot)``, which returns None to go on or ``(status, cause)`` to stop.
This one walks the default gait (``cs.WalkTask``) and stops as soon as the body has covered
a given distance, recording the tick's body height meanwhile.

    python examples/custom_task.py --distance 0.5
"""
import argparse

import numpy as np

import comet_sim as cs


class WalkTo(cs.WalkTask):
    """The default walk, finished ("ok") once the chassis is ``distance`` m ahead of its start."""

    distance = 0.5

    def __init__(self, cfg, robot, ctrl):
        super().__init__(cfg, robot, ctrl)
        self.x0 = None
        self.heights = []

    def after_step(self, k, t, robot):
        x, _, z = robot.d.qpos[:3]
        if self.x0 is None:
            self.x0 = float(x)
        self.heights.append(float(z))

    def get_termination(self, k, t, robot):
        if robot.d.qpos[0] - self.x0 >= self.distance:
            return "ok", f"reached {self.distance:g} m at t = {t:.2f} s"
        return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--distance", type=float, default=0.5, help="metres to walk")
    ap.add_argument("--controller", default="mbc@d")
    args = ap.parse_args(argv)
    WalkTo.distance = args.distance
    made = []

    def task(cfg, robot, ctrl):
        made.append(WalkTo(cfg, robot, ctrl))
        return made[-1]
    res = cs.run_walk(cs.walk_config(controller=args.controller, duration=120.0), task=task)
    z = np.array(made[0].heights)
    why = res.cause or f"{args.distance:g} m not reached in {res.t[-1] + 0.06:.0f} s"
    print(f"{args.controller}: {res.status}, {why}; body height {z.min():.3f}..{z.max():.3f} m "
          f"over {len(z)} ticks")


if __name__ == "__main__":
    main()
