"""What the benches share: the processes of one bringup run (by an environment tag), machine
figures, a bag's reception counts."""
from __future__ import annotations

import json
import os
import platform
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


def machine() -> str:
    """Cores, CPU model and Python version, for the first line of a bench's output."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {model or platform.processor()}, Python {platform.python_version()}"


def cpu_ticks() -> tuple[int, int]:
    """(steal, total) jiffies of the machine since boot (/proc/stat's first line)."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def longest_run(sequences: list[int]) -> int:
    """The most consecutive sequence numbers in ``sequences`` (any order; 0 when empty)."""
    longest, run, previous = 0, 0, None
    for sequence in sorted(set(sequences)):
        run = run + 1 if previous is not None and sequence == previous + 1 else 1
        longest = max(longest, run)
        previous = sequence
    return longest


def bag_reception(bag: Path) -> dict[str, dict[str, int]]:
    """The recorder's reception counts per topic of a finished bag (its metadata).

    Per topic: ``received``, ``lost_between`` (publication numbers skipped:
    lost in transport) and ``missed_before_first``. Raises FileNotFoundError
    or ValueError for an incomplete bag.
    """
    from hipwalk_bringup.ros import bag_reader

    metadata = bag_reader.read_metadata(bag)
    return json.loads(metadata.get("custom_data", {}).get("hipwalk.reception", "{}"))
