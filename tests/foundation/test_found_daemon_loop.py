"""The select loop of the daemon template."""
import signal
import subprocess
import sys
import textwrap
import time

import lcm

import lcmtypes
from mrobot_common import lcmbus
from mrobot_common.daemon import EXIT_LINK, EXIT_OK, EXIT_USAGE, ConfigError, LinkError, Loop, run_main


def test_timers_fire_in_order_on_fixed_deadlines():
    loop = Loop()
    fired = []
    t0 = time.monotonic()
    loop.call_every(0.02, lambda: fired.append(("tick", round((time.monotonic() - t0) / 0.02))))
    loop.call_later(0.05, lambda: fired.append(("once", 0)))
    loop.call_later(0.11, lambda: loop.stop("done"))
    loop.run(max_wait=0.5)
    loop.close()
    ticks = [k for name, k in fired if name == "tick"]
    assert len(ticks) >= 4 and ticks == sorted(ticks)
    assert ("once", 0) in fired and loop.stop_reason == "done"


def test_cancelled_timer_does_not_fire():
    loop = Loop()
    fired = []
    tid = loop.call_later(0.01, lambda: fired.append(1))
    loop.cancel(tid)
    loop.call_later(0.03, lambda: loop.stop())
    loop.run()
    loop.close()
    assert fired == []


def test_reader_callback_on_lcm_fd():
    lc = lcm.LCM("memq://")
    bus = lcmbus.Bus(lc)
    got = []
    bus.subscribe("R1_STATE", lambda c, m: (got.append(m.seq), loop.stop()))
    loop = Loop()
    loop.add_reader(bus.fileno(), lambda: bus.drain(0))
    loop.call_later(0.01, lambda: bus.publish("R1_STATE", lcmtypes.robot_state_t()))
    loop.call_later(2.0, lambda: loop.stop("timeout"))
    loop.run()
    loop.close()
    assert got == [0] and loop.stop_reason != "timeout"


def test_run_main_exit_codes():
    def cfg():
        raise ConfigError("team.toml:3: robot[0].id: bad")

    def link():
        raise LinkError("port vanished")
    assert run_main(lambda: None) == EXIT_OK
    assert run_main(cfg) == EXIT_USAGE
    assert run_main(link) == EXIT_LINK
    assert run_main(lambda: (_ for _ in ()).throw(OSError("io"))) == EXIT_LINK


def test_sigterm_during_loop_exits_cleanly_with_memq(py_env):
    """A signal while the loop waits on a memq:// LCM fd must not crash the process."""
    code = textwrap.dedent("""
        import lcm, sys
        from mrobot_common import lcmbus
        from mrobot_common.daemon import Loop
        lc = lcm.LCM("memq://"); bus = lcmbus.Bus(lc)
        loop = Loop(); loop.install_signal_handlers()
        loop.add_reader(bus.fileno(), lambda: bus.drain(0))
        loop.call_every(0.05, lambda: None)
        print("ready", flush=True)
        loop.run()
        loop.close()
        print("stopped:", loop.stop_reason, flush=True)
    """)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=py_env)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=10)
    assert p.returncode == 0
    assert "stopped: signal SIGTERM" in out
