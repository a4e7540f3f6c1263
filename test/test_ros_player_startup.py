"""The mocap player's start-up as a real process: up and answering at once, the take read
and synthesized while it spins (with progress lines), Ctrl-C at any moment a clean exit.

It ran through setup.py's entry point, as the installed executable and the launcher CMake
generates do. Measured on the shared-data demo take (cmu.tar.xz: the archive is
decompressed to find the take) on a 2-core machine.
"""

import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TAKE = "cmu/amc/13_30"          # the demo take, in the 23 MB cmu.tar.xz


def entry_point(name: str) -> tuple[str, str]:
    text = (ROOT / "setup.py").read_text(encoding="utf-8")
    (match,) = re.findall(rf'"{name} = ([\w.]+):(\w+)"', text)
    return match


class Player:
    """``mocap_player`` started as its launcher does; stderr lines collected as they come."""

    def __init__(self, env, *params: str):
        module, function = entry_point("mocap_player")
        launcher = f"import sys\nfrom {module} import {function}\nsys.exit({function}())\n"
        args = [sys.executable, "-c", launcher, "--ros-args"]
        for p in params:
            args += ["-p", p]
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(args, env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append((time.monotonic() - self.t0, line))

    def seen(self, pattern: str) -> float | None:
        for t, line in list(self.lines):
            if re.search(pattern, line):
                return t
        return None

    def wait_for(self, pattern: str, timeout: float = 90.0) -> float:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            t = self.seen(pattern)
            if t is not None:
                return t
            time.sleep(0.02)
        raise AssertionError(f"no line matching {pattern!r}: {self.text()}")

    def finish(self, timeout: float = 30.0) -> int:
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=5)
        return self.proc.returncode

    def text(self) -> str:
        return "".join(line for _, line in self.lines)


def test_ctrl_c_at_any_moment_of_start_up_exits_cleanly(ros_env):
    """SIGINT while Python imports the node, while the take is read, while its sensors are
    synthesized, and while it plays: status 0 and no traceback each time (an RCLError
    "context is invalid" or a KeyboardInterrupt traceback before)."""
    stages = {"importing": None, "reading the take": r"loading " + re.escape(TAKE),
              "synthesizing": r"synthesizing the sensors", "playing": r"\d+ samples \(IMUs"}
    players = {stage: Player(ros_env, f"take:={TAKE}") for stage in stages}
    try:
        time.sleep(1.0)
        players["importing"].proc.send_signal(signal.SIGINT)
        for stage, pattern in stages.items():
            if pattern is not None:
                players[stage].wait_for(pattern)
                players[stage].proc.send_signal(signal.SIGINT)
        for stage, player in players.items():
            rc = player.finish()
            assert rc == 0, f"Ctrl-C while {stage}: status {rc}\n{player.text()}"
            assert "Traceback" not in player.text(), f"Ctrl-C while {stage}:\n{player.text()}"
    finally:
        for player in players.values():
            if player.proc.poll() is None:
                player.proc.kill()


def test_player_answers_while_its_take_loads(ros_env):
    """The node spins from the start: its parameter service answers before the take is
    ready (it answered only once the take was read and synthesized)."""
    import rclpy
    from rcl_interfaces.srv import GetParameters

    player = Player(ros_env, f"take:={TAKE}")
    rclpy.init(args=[])
    try:
        node = rclpy.create_node("startup_probe")
        client = node.create_client(GetParameters, "/mocap_player/get_parameters")
        assert client.wait_for_service(timeout_sec=60.0), player.text()
        future = client.call_async(GetParameters.Request(names=["take"]))
        rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
        answered = time.monotonic() - player.t0
        assert future.result().values[0].string_value == TAKE
        ready = player.wait_for(r"\d+ samples \(IMUs")
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        player.proc.send_signal(signal.SIGINT)
        player.finish()
    loading = player.seen(r"loading ")
    assert loading is not None, player.text()          # progress is reported
    print(f"mocap_player: up and answering after {answered:.1f} s, take ready after "
          f"{ready:.1f} s (loading from {loading:.1f} s)")
    assert answered < ready, player.text()


def test_unreadable_take_exits_2_naming_it(ros_env, tmp_path):
    missing = tmp_path / "no_such_take.bvh"
    player = Player(ros_env, f"take:={missing}")
    rc = player.finish(timeout=90)
    assert rc == 2, player.text()
    assert str(missing) in player.text() and "Traceback" not in player.text()


def test_a_ctrl_c_inside_an_extension_import_is_a_stop_other_import_errors_are_not(monkeypatch):
    """rclpy's C extension turns a SIGINT during its initialisation into ImportError
    ('initialization failed') raised from the KeyboardInterrupt: that is a stop (status 0);
    an ImportError of its own (a missing package) still says so."""
    from types import SimpleNamespace

    from fusion_poser_ros.ros import entry

    def interrupted_import(name):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise ImportError("initialization failed") from e

    monkeypatch.setattr(entry, "importlib", SimpleNamespace(import_module=interrupted_import))
    assert entry.mocap_player() == 0

    def missing(name):
        raise ImportError("No module named 'rclpy'")

    monkeypatch.setattr(entry, "importlib", SimpleNamespace(import_module=missing))
    with pytest.raises(ImportError, match="rclpy"):
        entry.mocap_player()
    assert not entry.interrupted(ImportError("x")) and entry.interrupted(KeyboardInterrupt())
