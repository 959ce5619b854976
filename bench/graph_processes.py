"""What the benches share: find the processes of one bringup run by an environment tag."""
from __future__ import annotations

from pathlib import Path

#: Environment variable a bench sets on bringup (its children inherit it).
TAG_ENV = "HIPWALK_BENCH_TAG"


def tagged(tag: str) -> dict[int, str]:
    """PID -> ``[<namespace>/]<program>`` of the live processes carrying ``TAG_ENV=tag``."""
    needle = f"{TAG_ENV}={tag}".encode()
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            cmd = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        program = cmd[1] if len(cmd) > 1 and "python" in Path(cmd[0]).name else cmd[0]
        ns = next((part.split("__ns:=")[1] for part in cmd if "__ns:=" in part), "").strip("/")
        found[int(entry.name)] = f"{ns + '/' if ns else ''}{Path(program).name}"
    return found
