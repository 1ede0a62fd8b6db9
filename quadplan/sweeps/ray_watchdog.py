"""Stops what is left of a local Ray instance once its driver is gone: `python -m quadplan.sweeps.ray_watchdog DIR PID`.

The Ray executor starts this before Ray, in a session of its own, with a pipe on its stdin whose other
end only the driver (PID) holds. The pipe closes when the driver is done with Ray or dies (SIGKILL
included); then every process that holds a file open under DIR, the instance's private directory, is
killed, and DIR removed. Every process of the instance has its logs there from its start (gcs_server,
raylet, its agents, its workers); nothing else does. Ray kills gcs_server and the raylet with the
driver (PR_SET_PDEATHSIG), but its dashboard and runtime-env agents then wait a minute for the dead
GCS before they exit, and a worker a few seconds.

Only the standard library and psutil (installed, or the copy Ray ships): this starts in a fraction of a
second.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import time

GIVE_UP = 30.0   # s of killing after which whatever survives is left alone


def _psutil():
    """psutil as installed, or else the copy Ray ships in ray/thirdparty_files (the one Ray imports)."""
    try:
        import psutil
    except ImportError:
        import importlib.util

        for folder in importlib.util.find_spec("ray").submodule_search_locations:
            sys.path.insert(0, os.path.join(folder, "thirdparty_files"))   # as Ray does
        import psutil
    return psutil


def holders(folder: str, spare: int) -> list:
    """The processes other than `spare` and this one that hold a file open under `folder`."""
    psutil = _psutil()

    inside = os.path.join(os.path.realpath(folder), "")
    found = []
    for p in psutil.process_iter():
        if p.pid in (spare, os.getpid()):
            continue
        try:
            if any(f.path.startswith(inside) for f in p.open_files()):
                found.append(p)
        except (psutil.Error, OSError):   # gone, a zombie, or another user's
            continue
    return found


def stop(folder: str, spare: int) -> None:
    """SIGKILL the instance's processes until none is left, then remove its directory."""
    psutil = _psutil()

    deadline = time.monotonic() + GIVE_UP
    while time.monotonic() < deadline:
        procs = holders(folder, spare)
        if not procs:
            break
        for p in procs:
            with contextlib.suppress(psutil.Error):
                p.kill()
        psutil.wait_procs(procs, timeout=1.0)
    shutil.rmtree(folder, ignore_errors=True)


def main(argv: list[str]) -> None:
    folder, driver = argv
    sys.stdin.buffer.read()          # returns at end of file: the driver closed the pipe or died
    stop(folder, int(driver))


if __name__ == "__main__":
    main(sys.argv[1:])
