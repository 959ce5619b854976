"""Python <-> C++ (the firmware's header) agree byte for byte.

The host test program (firmware/test/host_test.cpp) is built here with g++
through firmware/Makefile into a temporary folder, so CI builds it.
"""
from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from hipwalk_driver.core import codec as C
from hipwalk_driver.core.supervisor import ValveSupervisor

FIRMWARE = Path(__file__).resolve().parents[3] / "firmware"


@pytest.fixture(scope="module")
def host_test(tmp_path_factory) -> Path:
    if shutil.which("g++") is None or shutil.which("make") is None:
        pytest.fail("g++ and make are needed to build firmware/test/host_test.cpp")
    build = tmp_path_factory.mktemp("firmware_build")
    result = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={build}", "all"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    return build / "host_test"


def run(program: Path, *args: str, stdin: str = "") -> str:
    result = subprocess.run([str(program), *args], input=stdin, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def test_cpp_selftest_passes(host_test):
    assert run(host_test, "selftest").strip() == "selftest: ok"


def test_cpp_reproduces_every_shared_vector_both_ways(host_test):
    out = run(host_test, "vectors", str(FIRMWARE / "test" / "vectors.txt"))
    assert out.strip().endswith("0 failure(s)"), out
    assert int(out.split("vectors: ")[1].split()[0]) >= 15


def test_the_sketch_compiles_against_host_stubs_of_the_arduino_api(tmp_path):
    result = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={tmp_path}", "sketch-syntax"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def random_frame(rng: random.Random) -> C.Frame:
    n = rng.randint(1, C.MAX_LEGS)
    u = lambda bits: rng.choice((0, (1 << bits) - 1, rng.getrandbits(bits)))  # noqa: E731
    kind = rng.randrange(5)
    if kind == 3:
        return C.IdentityFrame(u(8), u(8), u(8), u(64))
    if kind == 4:
        return C.IdentifyFrame(u(8))
    if kind == 0:
        return C.SensorFrame(u(32), u(32), u(8), u(8), u(8), u(16), u(32),
                             tuple(tuple(u(16) for _ in range(4)) for _ in range(n)))
    if kind == 1:
        return C.CommandFrame(u(32), u(8), u(8), u(8), tuple(u(16) for _ in range(n)))
    return C.ConfigFrame(u(32), u(16), u(16), tuple(tuple(u(16) for _ in range(3))
                                                    for _ in range(n)))


def test_cpp_encodes_random_frames_exactly_as_python(host_test):
    rng = random.Random(5)
    frames = [random_frame(rng) for _ in range(600)]
    out = run(host_test, "encode", stdin="".join(C.to_text(f) + "\n" for f in frames))
    assert out.split() == [C.encode(f).hex() for f in frames]


def test_cpp_decodes_python_streams_with_garbage_exactly_as_python(host_test):
    rng = random.Random(11)
    stream = bytearray()
    for _ in range(400):
        choice = rng.random()
        if choice < 0.15:
            stream += bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 80)))  # garbage
        elif choice < 0.25:
            wire = bytearray(C.encode(random_frame(rng)))
            wire[rng.randrange(len(wire) - 1)] ^= 1 << rng.randrange(8)  # one bit flipped
            stream += wire
        else:
            stream += C.encode(random_frame(rng))
    stream += b"\x55" * 300 + b"\x00"  # an over-long piece
    stream = bytes(stream)
    # Python, piece by piece, as the C++ FrameReader reports it.
    expected = []
    for piece in stream.split(b"\x00")[:-1]:
        if not piece:
            continue
        if len(piece) > C.MAX_ENCODED_SIZE:
            expected.append("error reason=length")
            continue
        try:
            expected.append(C.to_text(C.decode_frame(piece)))
        except C.FrameError as exc:
            expected.append(f"error reason={exc.reason}")
    # C++: the same stream cut into lines at arbitrary places.
    hex_stream = stream.hex()
    lines, i = [], 0
    while i < len(hex_stream):
        size = 2 * rng.randint(1, 90)
        lines.append(hex_stream[i:i + size])
        i += size
    got = run(host_test, "decode", stdin="\n".join(lines) + "\n").splitlines()
    assert got == expected
    assert sum(line.startswith("error") for line in expected) > 50  # the faults were exercised
    assert sum(not line.startswith("error") for line in expected) > 200


def python_supervise(script: list[str], n_legs: int, default_safe: int) -> list[str]:
    supervisor = ValveSupervisor(n_legs, default_safe)
    decoder = C.FrameDecoder(skip_partial=False)
    out = []
    for line in script:
        kind, t, *rest = line.split()
        t_us = int(t)
        if kind == "rx":
            for frame in decoder.feed(bytes.fromhex(rest[0])):
                if isinstance(frame, C.ConfigFrame):
                    supervisor.on_config(frame)
                elif isinstance(frame, C.CommandFrame):
                    supervisor.on_command(frame, t_us)
        else:
            supervisor.tick(t_us)
            out.append(" ".join(str(v) for v in (t_us, supervisor.safe_mask,
                                                  supervisor.watchdog_mask, *supervisor.outputs)))
    return out


def test_the_emulators_failsafe_behaves_exactly_like_the_firmwares(host_test):
    """Same scripted frames and times into the C++ and the Python ValveSupervisor."""
    rng = random.Random(3)
    n_legs = 2
    t = 0xFFFFFFFF - 3_000_000  # cross the 32-bit microsecond wrap on the way
    script = []
    heartbeat = 0
    for _ in range(6000):
        t = (t + 1000) & 0xFFFFFFFF
        r = rng.random()
        if r < 0.01:
            legs = tuple((rng.randint(1500, 2500), rng.randint(0, 1500), rng.randint(2500, 4095))
                         for _ in range(n_legs))
            if rng.random() < 0.2:
                legs = legs[:1]  # wrong leg count: refused
            frame = C.ConfigFrame(rng.getrandbits(32), rng.choice((50, 20, 51, 0)), 1000, legs)
            script.append(f"rx {t} {C.encode(frame).hex()}")
        elif r < 0.6:
            if rng.random() > 0.05:
                heartbeat = (heartbeat + 1) & 0xFF  # else a repeated heartbeat
            frame = C.CommandFrame(rng.getrandbits(32), heartbeat, rng.choice((3, 3, 3, 1, 2, 0)),
                                   rng.choice((3, 3, 1, 2, 0)),
                                   tuple(rng.getrandbits(12) for _ in range(n_legs)))
            wire = C.encode(frame)
            if rng.random() < 0.05:
                wire = wire[:3] + bytes([wire[3] ^ 0x21]) + wire[4:]  # corrupted
            script.append(f"rx {(t + rng.randint(0, 999)) & 0xFFFFFFFF} {wire.hex()}")
        elif r < 0.75:
            t = (t + rng.choice((10_000, 45_000, 60_000))) & 0xFFFFFFFF  # commands stop a while
        script.append(f"tick {t}")
    got = run(host_test, "supervise", str(n_legs), "2048", stdin="\n".join(script) + "\n")
    expected = python_supervise(script, n_legs, 2048)
    assert got.splitlines() == expected
    masks = {line.split()[2] for line in expected}
    assert {"0", "1", "2", "3"} <= masks  # watchdog trips of either leg and both happened
