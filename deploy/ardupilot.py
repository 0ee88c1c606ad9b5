"""ArduCopter SITL, the real firmware built by scripts/build_ardupilot.sh, as a child process.

``binary()`` finds the build for the pins in deploy/ardupilot_pins.txt (None, with
``why_absent()`` saying how to build it, when there is none). ``ArduCopterSITL`` starts it in a
scratch directory (its eeprom lives there) with ArduPilot's own copter defaults
(Tools/autotest/default_params/copter.parm) plus the overrides given, the home at deploy.sitl's
home, MAVLink on ``serial0`` (e.g. ``udpclient:127.0.0.1:14550``: SITL sends to the bridge's
udpin port) and any further serial ports. Nothing here sets GUID_OPTIONS or ATC_ANGLE_BOOST:
the bridge must (deploy/autopilot.py).
"""
from __future__ import annotations

import hashlib
import os
import socket
import subprocess
from pathlib import Path

__all__ = ["PINS", "pins", "cache_dir", "binary", "source_dir", "why_absent", "ArduCopterSITL", "HOME"]

PINS = Path(__file__).with_name("ardupilot_pins.txt")
HOME = "47.397742,8.545594,488,0"  # deploy.sitl's home (PX4 SITL's default), yaw north


def _pin_lines() -> list[str]:
    return [ln for ln in PINS.read_text().splitlines(keepends=True) if not ln.startswith("#") and ln.split()]


def pins() -> list[tuple[str, str, str]]:
    """(path in tree, owner/name, commit) per source tree; the main tree (".") first."""
    return [tuple(ln.split()[:3]) for ln in _pin_lines()]  # type: ignore[misc]


def pins_hash() -> str:
    """The hash scripts/build_ardupilot.sh stamps a build with (sha256 of the pin lines)."""
    return hashlib.sha256("".join(ln if ln.endswith("\n") else ln + "\n" for ln in _pin_lines()).encode()).hexdigest()[:16]


def cache_dir() -> Path:
    root = Path(os.environ.get("MINESAR_CACHE", Path.home() / ".cache" / "minesar"))
    return root / "ardupilot" / pins()[0][2][:12]


def source_dir() -> Path:
    return cache_dir() / "src"


def binary() -> Path | None:
    """The ArduCopter SITL binary built for these pins, or None."""
    b = source_dir() / "build" / "sitl" / "bin" / "arducopter"
    stamp = cache_dir() / "BUILT"
    try:
        ok = f"pins {pins_hash()}" in stamp.read_text().splitlines()
    except OSError:
        return None
    return b if ok and os.access(b, os.X_OK) else None


def why_absent() -> str:
    return (f"ArduCopter SITL not built for deploy/ardupilot_pins.txt (expected {source_dir()}/build/sitl/bin/"
            f"arducopter with a matching {cache_dir()}/BUILT): run scripts/build_ardupilot.sh (~6.5 min on 2 cores)")


def _free(kind: int, port: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_instance(start: int = 1, stop: int = 60) -> int:
    """An instance number whose ports are free now: SITL's TCP serial ports (5760 + 10 N + 0..9) and
    the JSON backend's UDP port (9002 + 10 N)."""
    for n in range(start, stop):
        if all(_free(socket.SOCK_STREAM, 5760 + 10 * n + k) for k in range(10)) \
                and _free(socket.SOCK_DGRAM, 9002 + 10 * n):
            return n
    raise RuntimeError(f"no SITL instance in {start}..{stop - 1} has its ports free")


def _die_with_parent() -> None:
    """Child side of Popen: SIGKILL when the parent dies (Linux prctl), so a killed run leaves no SITL."""
    try:
        import ctypes
        import signal
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class ArduCopterSITL:
    """One ArduCopter SITL process; ``stop()`` (or the context manager) ends it."""

    def __init__(self, workdir: str | Path, serial0: str, model: str = "quad", params: dict[str, float] | None = None,
                 speedup: float = 1.0, serials: dict[int, str] | None = None, instance: int = 0,
                 binary_path: str | Path | None = None) -> None:
        b = Path(binary_path) if binary_path else binary()
        if b is None:
            raise FileNotFoundError(why_absent())
        if speedup <= 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        defaults = [str(source_dir() / "Tools" / "autotest" / "default_params" / "copter.parm")]
        if params:
            extra = self.workdir / "minesar.parm"
            extra.write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
            defaults.append(str(extra))
        self.cmd = [str(b), "--model", model, "--speedup", f"{speedup:g}", "--home", HOME, "-w", "-I", str(instance),
                    "--defaults", ",".join(defaults), "--serial0", serial0]
        for k, dev in sorted((serials or {}).items()):
            self.cmd += [f"--serial{k}", dev]
        self.log_path = self.workdir / "arducopter.log"
        self.proc: subprocess.Popen | None = None

    def start(self) -> "ArduCopterSITL":
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(self.cmd, cwd=self.workdir, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_tail(self, n: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self.proc is not None:
            self._log.close()

    def __enter__(self) -> "ArduCopterSITL":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
