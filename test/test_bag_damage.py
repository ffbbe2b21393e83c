"""Damaged MCAP bags (a real recorder bag, ``bags/sample_none``): flipped bytes, zeroed holes
and truncations give the readable messages plus one note naming the file and the byte offsets,
or one clear error line naming them; never a traceback. A bounded hypothesis fuzz over byte
damage keeps it that way."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hermite_vla_ros.analysis.analyze import analyze_bag
from vla_contracts.bags.reader import read_bag
from vla_contracts.bags.source import BagError

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "bags" / "sample_none" / "sample_none_0.mcap"
pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def clean() -> bytes:
    return SAMPLE.read_bytes()


@pytest.fixture(scope="module")
def clean_steps() -> int:
    return analyze_bag(SAMPLE).metrics["n_steps"]


def _flip(data: bytes, offset: int, n: int = 64) -> bytes:
    b = bytearray(data)
    b[offset:offset + n] = bytes(x ^ 0xFF for x in b[offset:offset + n])
    return bytes(b)


def _hole(data: bytes, offset: int, n: int) -> bytes:
    b = bytearray(data)
    b[offset:offset + n] = bytes(len(b[offset:offset + n]))
    return bytes(b)


def _ranges(note: str) -> list[tuple[int, int]]:
    return [(int(a), int(b)) for a, b in re.findall(r"bytes (\d+)\.\.(\d+) unreadable", note)]


def test_a_flipped_record_length_is_skipped_and_named(tmp_path, clean, clean_steps):
    """64 bytes flipped at 30000 hit a message's record length inside a chunk (it was an
    OverflowError traceback): that message is skipped, everything else is read, and one note
    names the file and a byte range covering the damage."""
    path = tmp_path / "flip.mcap"
    path.write_bytes(_flip(clean, 30000))
    m = analyze_bag(path).metrics
    assert m["n_steps"] >= clean_steps - 1
    notes = [n for n in m["notes"] if n.startswith("flip.mcap: ")]
    assert len(notes) == 1, m["notes"]
    (a, b), = _ranges(notes[0])
    assert a <= 30064 and b >= 30000, notes[0]
    assert "of 3387 (1 skipped)" in notes[0], notes[0]


def test_a_flipped_payload_is_skipped_naming_file_and_offset(tmp_path, clean, clean_steps):
    """Flipped bytes inside a string payload (it was a bare "'utf-8' codec can't decode")."""
    path = tmp_path / "payload.mcap"
    path.write_bytes(_flip(clean, 35700))
    m = analyze_bag(path).metrics
    assert m["n_steps"] == clean_steps
    note, = [n for n in m["notes"] if "do not decode" in n]
    found = re.search(r"first at payload\.mcap byte (\d+): a (/\S+) message does not decode", note)
    assert found, note
    assert 35000 <= int(found.group(1)) <= 35764, note  # the record holding the flipped bytes


def test_messages_after_a_zeroed_hole_are_recovered(tmp_path, clean, clean_steps):
    """A zeroed 20 KB hole (it stopped reading there: 54 of 712 steps)."""
    path = tmp_path / "hole.mcap"
    path.write_bytes(_hole(clean, 300_000, 20_480))
    m = analyze_bag(path).metrics
    assert clean_steps - 40 <= m["n_steps"] < clean_steps  # 20 KB of ~1.1 MB lost, no more
    note, = [n for n in m["notes"] if n.startswith("hole.mcap: ")]
    ranges = _ranges(note) or [(int(re.search(r"bytes (\d+)\.\.", note).group(1)), 0)]
    assert 300_000 <= ranges[0][0] <= 320_480, note
    assert "skipped" in note and "recovered" in note, note


def test_a_damaged_header_is_one_line_naming_file_and_offset(tmp_path, clean):
    path = tmp_path / "magic.mcap"
    path.write_bytes(_flip(clean, 0, 4))
    with pytest.raises(BagError, match=r"magic\.mcap: not an MCAP file .* at byte 0"):
        read_bag(path)


def _cli(*args: str) -> subprocess.CompletedProcess:
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    return subprocess.run([sys.executable, "-m", "hermite_vla_ros.cli.main", *args], env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("command", ["analyze", "replay"])
def test_analyze_and_replay_print_the_damage_note(command, tmp_path, clean):
    path = tmp_path / "hole.mcap"
    path.write_bytes(_hole(_flip(clean, 30000), 300_000, 20_480))
    extra = ["--blend", "ruckig"] if command == "replay" else []
    proc = _cli(command, str(path), *extra)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "Traceback" not in out, out
    notes = [line for line in out.splitlines() if line.startswith("note: hole.mcap: bytes ")]
    assert len(notes) == 1, out
    note = notes[0]
    found = re.fullmatch(r"note: hole\.mcap: bytes (\d+)\.\.(\d+) unreadable \(.+\), and (\d+) "
                         r"more damaged range\(s\) up to byte (\d+); recovered (\d+) wanted "
                         r"messages of (\d+) \((\d+) skipped\)", note)
    assert found, note
    first_start, first_end, more, last_end, recovered, wanted, skipped = map(int, found.groups())
    assert first_start <= 30000 and first_end >= 30064, note  # the flipped bytes
    assert more == 2, note  # the flip and the hole: three ranges in all
    assert 320_480 <= last_end < 330_000, note  # the hole ends at byte 320480
    assert recovered + skipped == wanted == {"analyze": 3387, "replay": 3423}[command], note


DAMAGE = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 1_120_816), st.integers(1, 256),
              st.integers(1, 255)),
    st.tuples(st.just("hole"), st.integers(0, 1_120_816), st.integers(1, 40_000), st.just(0)),
    st.tuples(st.just("truncate"), st.integers(0, 1_120_816), st.just(0), st.just(0)),
)


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(damage=st.lists(DAMAGE, min_size=1, max_size=3))
def test_fuzz_byte_damage_gives_data_or_one_line(damage, tmp_path, clean):
    """Bounded fuzz (40 derandomized examples) over flips, holes and truncations of the real
    bag: analysis either returns data or raises one BagError line naming the file and a byte
    offset; anything else (a traceback) fails."""
    b = bytearray(clean)
    for kind, offset, n, xor in damage:
        if kind == "flip":
            b[offset:offset + n] = bytes(x ^ xor for x in b[offset:offset + n])
        elif kind == "hole":
            b[offset:offset + n] = bytes(len(b[offset:offset + n]))
        else:
            del b[offset:]
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(bytes(b))
    try:
        m = analyze_bag(path).metrics
    except BagError as exc:
        text = str(exc)
        assert "\n" not in text and "fuzz.mcap" in text and "byte" in text, text
        return
    assert m["n_steps"] > 0
