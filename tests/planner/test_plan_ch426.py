"""Ch. 4.2.6 (teams/ch4.2.6.toml): five P3-DX, law (4.7) of order 2, desired distance
1.2 m, no collision avoidance, three starts, 40 s. The team file's planner options go
through the daemon's own parser, its start poses become the odometry origins (as the
launcher passes them), and the planner daemon's core drives a kinematic plant that
publishes each robot's odometry. The thesis: "after around 20 seconds, distances among
robots are very close to our setting desired distance and no collision is observed"."""
import math
import os
import sys
from pathlib import Path

import lcm
import numpy as np
import pytest

from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from mrobot_launch import team as team_file
from host.planner.live import PlannerCore, TeamEntry, build_parser, load_team, params_from_args

sys.path.insert(0, os.path.dirname(__file__))
from planner_plant import Plant, run_closed_loop  # noqa: E402

TEAM = Path(__file__).resolve().parents[2] / "teams" / "ch4.2.6.toml"


class OdometryPlant(Plant):
    """The plant moves in the common frame; each robot reports its own odometry, which
    starts at zero at its start pose (like the simulator and the real robots)."""

    def __init__(self, *a, origins, **kw):
        super().__init__(*a, **kw)
        self.origins = origins

    def publish(self):
        wx, wy, wth = self.x, self.y, self.th
        ox = np.array([o[0] for o in self.origins])
        oy = np.array([o[1] for o in self.origins])
        oth = np.array([o[2] for o in self.origins])
        c, s = np.cos(oth), np.sin(oth)
        self.x = c * (wx - ox) + s * (wy - oy)
        self.y = -s * (wx - ox) + c * (wy - oy)
        self.th = wth - oth
        try:
            super().publish()
        finally:
            self.x, self.y, self.th = wx, wy, wth


def test_team_file_is_the_thesis_setting():
    team = team_file.load(TEAM)
    assert len(team.robots) == 5 and {r.model for r in team.robots} == {"p3dx-sh"}
    args = team.overrides["planner"].args
    p = params_from_args(build_parser().parse_args(args))
    assert (p.law, p.order, p.a, p.avoidance, p.neighbourhood) == ("4.7", 2.0, 1.2, "none",
                                                                  "gabriel")
    assert (p.v_max, p.a_max, p.omega_max) == (0.4, 0.2, math.radians(5))
    entries = load_team(str(TEAM))
    assert all(e.model.radius_m == 0.3 and e.model.mass_kg == 12.0 for e in entries)
    for r in team.robots:
        assert len(r.extra["starts"]) == 3 and list(r.start) == r.extra["starts"][0]


@pytest.mark.parametrize("experiment", [0, 1, 2])
def test_three_starts_deploy_to_12m_in_40s_without_collision(experiment):
    team = team_file.load(TEAM)
    args = team.overrides["planner"].args
    p = params_from_args(build_parser().parse_args(args))
    models = {e.robot_id: e.model for e in load_team(str(TEAM))}
    starts = [r.extra["starts"][experiment] for r in team.robots]
    origins = [(s[0], s[1], math.radians(s[2])) for s in starts]
    entries = [TeamEntry(r.id, models[r.id], o) for r, o in zip(team.robots, origins)]
    clock = FakeClock()
    bus = Bus(lcm.LCM("memq://"), clock.monotonic, clock.utime)
    core = PlannerCore(bus, clock, p, entries)
    plant = OdometryPlant(bus, clock, [e.robot_id for e in entries], [o[0] for o in origins],
                          [o[1] for o in origins], [o[2] for o in origins],
                          [models[e.robot_id].radius_m for e in entries], lag_s=0.2,
                          origins=origins)
    rec = []
    run_closed_loop(core, plant, bus, clock, 40.0, record=rec)
    rec = np.array(rec)                      # mean Gabriel distance every 0.2 s
    assert plant.max_contacts == 0 and plant.min_gap > 0.05
    assert rec[0] < 0.95                      # a compact start
    after20 = rec[100:]
    assert np.all(np.abs(after20 - 1.2) <= 0.1 * 1.2), after20.round(3)
    assert abs(after20.mean() - 1.2) <= 0.05 * 1.2
    assert abs(rec[-1] - 1.2) <= 0.05 * 1.2
    assert core.count.commands_sent == 5 * 200 and core.count.bad_states == 0
