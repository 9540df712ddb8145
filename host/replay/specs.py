"""The daemons under process replay (:mod:`host.replay.procreplay`), each through the
narrowest interface that still runs its real code:

- ``planner``: :class:`host.planner.live.PlannerCore`, configured from the team file and
  the ``[daemon.planner] args`` the run used, fed ``R*_STATE``, ticked every control
  period; outputs ``R*_MOTION_CMD`` and ``R*_LAYER_DEPTH``.
- ``localizer``: :class:`host.localizer.daemon.LocalizerCore` with the launcher's
  defaults (thesis intrinsics, default rig and filter), fed ``R*_CAMERA_FRAME`` and
  ``R*_STATE``; outputs ``R*_LANDMARKS``, ``R*_CAMERA_POSE``, ``R*_FUSED_POSE``.
- ``odometry``: arcosd's encoder odometry (:class:`onboard.odometry.EncoderOdometry`),
  fed the calibration ``R*_FW_CONFIG`` says it uses and the encoder accumulators
  (``left_ticks``/``right_ticks``) of ``R*_STATE``, i.e. what the daemon integrated; the
  output is ``R*_STATE`` with only the odometry fields set (pose and accumulators), for
  the states whose ``pose_source`` is the encoder odometry. This
  leaves out arcosd's link and configuration code, which replays cannot drive.
- ``rmmt_daq``: the RMMT acquisition controller, :class:`onboard.rmmt_daq.daemon.RmmtDaemon`
  whole, with the simulated interface box and data board of :mod:`sim.rmmt` driven from
  the log's ground truth, on its own input log (a scan on the in-process rig); see
  :mod:`host.replay.rmmt_spec`.

To add a daemon: a function returning a :class:`Spec`, listed in :data:`SPECS`.
"""
from __future__ import annotations

from pathlib import Path

from mrobot_common import channels
from host.replay import rmmt_spec
from host.replay.procreplay import Spec

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data" / "replay"
TEAM = DATA / "team.toml"
INPUT_LOG = DATA / "demo3.lcmlog"


def reference_log(name: str) -> Path:
    return DATA / f"{name}_ref.lcmlog"


def input_log(spec: Spec) -> Path:
    """The log a spec is replayed on: its own, else the 3-robot demo run."""
    return spec.input_log or INPUT_LOG


# ---------------------------------------------------------------------- planner
def planner_args(team_path=TEAM) -> list[str]:
    from mrobot_launch import team as team_mod
    t = team_mod.load(team_path)
    ov = t.overrides.get("planner")
    return ["--team", str(team_path), *(ov.args if ov else [])]


def planner(team_path=TEAM, param_overrides: dict | None = None) -> Spec:
    """``param_overrides``: Params fields to change (a gain), for the tests that prove
    the replay notices."""
    from host.planner import live
    a = live.build_parser().parse_args(planner_args(team_path))
    params = live.params_from_args(a)
    if param_overrides:
        params = params.with_(**param_overrides)
    team = live.load_team(a.team)

    def build(bus, clock):
        return live.PlannerCore(bus, clock, params, team=team, source=a.source,
                                stale_s=a.stale_after, valid_for_s=a.valid_for,
                                default_model=a.model)
    outs = [channels.get(k).regex().strip("^$") for k in ("MOTION_CMD", "LAYER_DEPTH")]
    return Spec("planner", inputs=channels.get("STATE").regex().strip("^$"),
                outputs="|".join(outs), build=build, period_s=a.period,
                # the command signature depends on keys and counters, not on behaviour
                ignore={"MOTION_CMD": ("auth_mac", "auth_counter", "auth_key_id")},
                # a set of neighbours; its order follows the edge search (numpy or the
                # native kernel, whichever this machine built)
                unordered={"LAYER_DEPTH": ("neighbour_id",)})


# ---------------------------------------------------------------------- localiser
class _LocalizerHarness:
    def __init__(self, core):
        self.core = core

    def after_input(self):
        self.core.process_pending()


def localizer() -> Spec:
    from host.localizer.daemon import IntrinsicsSource, LocalizerCore

    def build(bus, clock):
        return _LocalizerHarness(LocalizerCore(bus, clock, IntrinsicsSource()))
    ins = [channels.get(k).regex().strip("^$") for k in ("CAMERA_FRAME", "STATE")]
    outs = [channels.get(k).regex().strip("^$") for k in ("LANDMARKS", "CAMERA_POSE", "FUSED_POSE")]
    # image processing and the solvers go through OpenCV and LAPACK: allow for the last
    # digits differing between builds, nothing more
    return Spec("localizer", inputs="|".join(ins), outputs="|".join(outs), build=build,
                tolerance={"*": 1e-7}, rel_tol=1e-7)


# ---------------------------------------------------------------------- odometry
class OdometryHarness:
    """Per robot, the daemon's EncoderOdometry fed what arcosd integrated."""

    def __init__(self, bus):
        import lcmtypes
        from onboard import odometry
        self.lt, self.odo_mod, self.bus = lcmtypes, odometry, bus
        self.odo: dict[int, object] = {}
        self.mine: list[bytes] = []             # own outputs come back on the same channel
        bus.subscribe(channels.get("FW_CONFIG").regex(), self.on_config)
        bus.lc.subscribe(channels.get("STATE").regex(), self.on_raw_state)

    def on_raw_state(self, ch, data):
        if self.mine and self.mine[0] == data:
            self.mine.pop(0)
            return
        self.on_state(ch, self.lt.robot_state_t.decode(data))

    def _odo(self, rid):
        if rid not in self.odo:
            self.odo[rid] = self.odo_mod.EncoderOdometry()
        return self.odo[rid]

    def on_config(self, ch, m):
        """The calibration the daemon's odometry uses: the ``used_*`` values it states
        (the CONFIGpac's or the model's), else the CONFIGpac's own fields."""
        rid = channels.lookup(ch)[1]
        used = (getattr(m, "used_ticks_mm", 0), getattr(m, "used_rev_count", 0),
                getattr(m, "used_drift_factor", 0))
        ticks, rev, drift = used if used[0] and used[1] else (m.ticks_mm, m.rev_count,
                                                             m.drift_factor or 0)
        try:
            self._odo(rid).set_calibration(self.odo_mod.Calibration(ticks, rev, drift))
        except ValueError:
            pass                                # arcosd keeps the previous calibration too

    def on_state(self, ch, m):
        rid = channels.lookup(ch)[1]
        odo = self._odo(rid)
        odo.update(m.left_ticks, m.right_ticks)
        # the pose is compared where the daemon stated its encoder odometry as the pose
        if odo.calib is None or getattr(m, "pose_source", 0) != self.lt.robot_state_t.POSE_ENCODER:
            return
        out = self.lt.robot_state_t()
        out.utime, out.robot_id = m.utime, rid
        out.x_m, out.y_m, out.theta_rad = odo.x_mm / 1000.0, odo.y_mm / 1000.0, odo.theta
        out.left_ticks, out.right_ticks = odo.left_ticks, odo.right_ticks
        out.seq = m.seq
        data = out.encode()
        self.mine.append(data)
        self.bus.lc.publish(ch, data)


def odometry() -> Spec:
    ins = [channels.get(k).regex().strip("^$") for k in ("FW_CONFIG", "STATE")]
    return Spec("odometry", inputs="|".join(ins), outputs=channels.get("STATE").regex().strip("^$"),
                build=lambda bus, clock: OdometryHarness(bus), tolerance={"*": 1e-12},
                rel_tol=1e-12)


SPECS = {"planner": planner, "localizer": localizer, "odometry": odometry,
         "rmmt_daq": rmmt_spec.rmmt_daq}
