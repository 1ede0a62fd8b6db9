"""The rerun viewer as a process: finding the `rerun` executable, verifying a file, opening a recording
bound to loopback, and headless screenshots (a viewer started and stopped as a whole process group).

Recording episodes is `quadplan.outputs.record`'s job; this module only runs the viewer on what it wrote.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

VIEWER_BIND = "127.0.0.1"   # rerun's own default is every interface (0.0.0.0:9876)


def viewer_command(exe: str, path: str) -> list[str]:
    """The rerun viewer on `path`, its server bound to the loopback interface only."""
    return [exe, "--bind", VIEWER_BIND, path]


def rerun_executable() -> str:
    """The `rerun` CLI installed with rerun-sdk (next to this interpreter, else on PATH)."""
    import shutil

    here = Path(sys.executable).parent / "rerun"
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun executable (installed with rerun-sdk) was not found")
    return found


def verify(path) -> subprocess.CompletedProcess:
    """`rerun rrd verify PATH`: returncode 0 when the file is valid."""
    return subprocess.run([rerun_executable(), "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120)


VULKAN_PACKAGE = "mesa-vulkan-drivers"   # Debian/Ubuntu: Mesa's Vulkan drivers, lavapipe among them
_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/usr/local/share/vulkan/icd.d", "/etc/vulkan/icd.d")


class ScreenshotError(RuntimeError):
    """`screenshot()` could not render; the message is one line saying why and what to install."""


def vulkan_drivers() -> list[str]:
    """The Vulkan driver manifests (ICD files) the Vulkan loader would find, as far as we can tell:
    those named by VK_DRIVER_FILES / VK_ICD_FILENAMES if set, else the *.json of the standard
    directories (Linux). Empty: no Vulkan driver is installed."""
    import glob
    import os

    named = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    if named:
        return [f for f in named.split(os.pathsep) if f and os.path.isfile(f)]
    dirs = list(_ICD_DIRS) + [os.path.join(d, "vulkan", "icd.d")
                              for d in os.environ.get("XDG_DATA_DIRS", "").split(os.pathsep) if d]
    return sorted({f for d in dirs for f in glob.glob(os.path.join(d, "*.json"))})


def _no_vulkan_error() -> ScreenshotError:
    return ScreenshotError(f"screenshot: the headless rerun viewer needs a Vulkan driver and none is installed "
                           f"(no ICD file in {', '.join(_ICD_DIRS)}); install one, e.g. `apt-get install "
                           f"{VULKAN_PACKAGE}` on Debian/Ubuntu (its lavapipe renders in software)")


def screenshot(rrd, png, at: float | None = None, size: tuple[int, int] = (1600, 900),
               settle: float = 2.0) -> Path:
    """Save a PNG of the viewer showing `rrd` at sim time `at` (s; None = the end), headless.

    Starts `rerun --headless` on a free port (a Vulkan driver is needed: Mesa's lavapipe, Debian
    package mesa-vulkan-drivers, will do), drives it with the experimental
    `rerun.experimental.ViewerClient` and stops it again. Raises `ScreenshotError` (one line) when the
    viewer cannot render: without a Vulkan driver it names the missing driver and the package.
    """
    import os
    import socket
    import time

    from rerun.experimental import ViewerClient

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, RUST_LOG="error")
    proc = subprocess.Popen([rerun_executable(), "--headless", "--hide-welcome-screen", "--window-size",
                             f"{size[0]}x{size[1]}", "--bind", VIEWER_BIND, "--port", str(port)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        client, deadline = None, time.monotonic() + 30.0
        while client is None:
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
            except Exception:
                client = None
                if proc.poll() is not None or time.monotonic() > deadline:
                    if not vulkan_drivers():
                        raise _no_vulkan_error() from None
                    raise ScreenshotError("screenshot: the headless rerun viewer did not start") from None
                time.sleep(0.2)
        try:
            client.open([str(Path(rrd).resolve())])
            if at is None:
                rec = client.get_state().recordings[0]
                at = next(t.end for t in rec.timelines if t.name == "sim_time") / 1e9
            client.set_time("sim_time", duration=float(at), play_state="paused")
            time.sleep(settle)                      # let the views fetch their chunks and repaint
            client.save_screenshot(str(Path(png).resolve()))
        except (ConnectionError, OSError) as e:
            # The viewer answers until its renderer starts; without a Vulkan driver it then exits.
            if not vulkan_drivers():
                raise _no_vulkan_error() from None
            raise ScreenshotError(f"screenshot: the headless rerun viewer failed: "
                                  f"{' '.join(str(e).split()) or type(e).__name__}") from None
    finally:
        # The `rerun` entry point runs the viewer as a child of its own: stop the whole process group,
        # or the viewer keeps running (and listening) after the entry point has gone.
        _stop_group(proc)
    return Path(png)


def _stop_group(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """SIGTERM to the process group `proc` leads (started with start_new_session), SIGKILL to what is
    left of it after `timeout`."""
    import os
    import signal
    import time

    def alive() -> bool:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return False
        return True

    for sig in (signal.SIGTERM, signal.SIGKILL):
        if alive():
            os.killpg(proc.pid, sig)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            proc.poll()                      # reap the leader, or the group never empties
            if not alive():
                return
            time.sleep(0.05)


