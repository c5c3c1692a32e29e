"""Damaged logs: seeded byte mutations, truncations and splices of a tiny log.

Whatever the damage, reading ends normally or in an MhriError; no other exception
escapes and no case takes long (a watchdog fails a case that runs past its bound).
"""

from __future__ import annotations

import signal
import struct

import numpy as np
import pytest

from mhri_replay.apps.info import inspect_log
from mhri_replay.core.errors import MhriError
from mhri_replay.logs.reader import SessionLog

pytestmark = pytest.mark.slow  # fuzzing

CASE_SECONDS = 5  # a case is a ~20 KB file; anything near this bound is a hang


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def read_everything(path) -> None:
    log = SessionLog(path)
    for _ in log.messages():
        pass
    for _ in log.windows():
        pass
    inspect_log(path)


def check(path, data: bytes, label: str) -> None:
    path.write_bytes(data)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_SECONDS)
    try:
        read_everything(path)
    except MhriError:
        pass
    except Hang:
        pytest.fail(f"{label}: reading took over {CASE_SECONDS} s")
    except Exception as e:  # any other exception is the failure looked for
        (path.parent / f"escape-{label}.mcap").write_bytes(data)
        pytest.fail(f"{label}: {type(e).__name__} escaped: {e}")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from conftest import write_log

    made = write_log(
        tmp_path_factory.mktemp("fuzz") / "tiny.mcap", seconds=3, fps=5, size=(32, 24), audio=False
    )
    data = made.path.read_bytes()
    assert 8_000 < len(data) < 30_000
    return data


def test_byte_mutations(tiny, tmp_path):
    rng = np.random.default_rng(1)
    p = tmp_path / "m.mcap"
    for case in range(1200):
        b = bytearray(tiny)
        for _ in range(int(rng.integers(1, 9))):
            b[int(rng.integers(8, len(b)))] = int(rng.integers(0, 256))
        check(p, bytes(b), f"mutate-{case}")


def test_length_fields_set_huge(tiny, tmp_path):
    """Overwrite 8-byte windows with huge or off-by-a-little values: the lengths and
    sizes a reader might trust."""
    rng = np.random.default_rng(2)
    p = tmp_path / "h.mcap"
    values = [2**64 - 1, 2**63, 2**40, 2**31, len(tiny) * 4, 0]
    for case in range(800):
        b = bytearray(tiny)
        at = int(rng.integers(8, len(b) - 8))
        v = (
            values[case % len(values)]
            if case % 3
            else struct.unpack_from("<Q", b, at)[0] + int(rng.integers(-4, 5))
        )
        struct.pack_into("<Q", b, at, v % 2**64)
        check(p, bytes(b), f"huge-{case}")


def test_truncations_and_splices(tiny, tmp_path):
    rng = np.random.default_rng(3)
    p = tmp_path / "s.mcap"
    n = len(tiny)
    for case in range(900):
        kind = case % 3
        a, b = sorted(int(x) for x in rng.integers(0, n, 2))
        if kind == 0:  # cut, then maybe a tail of another part appended
            data = tiny[:b] + (tiny[a : a + int(rng.integers(0, 200))] if case % 2 else b"")
        elif kind == 1:  # a range deleted
            data = tiny[:a] + tiny[b:]
        else:  # a range copied into another place
            at = int(rng.integers(0, n))
            data = tiny[:at] + tiny[a:b] + tiny[at:]
        check(p, data, f"splice-{case}")


def test_random_files_with_magic(tmp_path):
    rng = np.random.default_rng(4)
    p = tmp_path / "r.mcap"
    for case in range(300):
        body = rng.integers(0, 256, int(rng.integers(0, 600)), dtype=np.uint8).tobytes()
        check(p, b"\x89MCAP0\r\n" + body, f"random-{case}")
