"""Behaviour is kept: tracks.csv, the archive's records and the .rrd content equal the committed digests.

The digests in `tests/data/behaviour_digests.json` were first made on commit 5528930 (before
issue 11's redesign), which this test showed the redesign kept, by `tests/behaviour_digest.py`,
for each method on three recordings: simulated case 4 seen by an OS1-32 (MCAP) and by a VLP-16
(ROS 1 bag), 10 s each, and the real Jaemin seq A capture (skipped when ../shared/data is absent).
They were remade once on purpose, for issue 15 (the tracker's appearance cost and last-seen
reacquisition, the pairs' cost terms on the record): the voting and hybrid outputs changed;
the svm method's only in the archive's JSON schemas of Association and Votes (new fields), its
tracks, .rrd and summary stayed equal. Remade again for the cut through an empty band
(`[segments] split_gap_m`) and the tracker's rescue cost, probation gate and fragment rule: the
voting and hybrid outputs changed (on Jaemin seq A the voting tracks stayed equal), the svm
method's not at all. Remade for background learning leaving out only what the shape and the
normals both call a person and no piece of a wall (`evidence.surface_pieces`): only the voting and
hybrid runs on Jaemin seq A changed, in their records (archive, .rrd, summary), their tracks
stayed equal. Records written faster since (issue 14: the .rrd's rows
as columns, the archive's zstd) kept them. Stage milliseconds are frozen at 0 for the
comparison; every other value on the record is compared exactly.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

import behaviour_digest as digest

EXPECTED = json.loads((Path(__file__).parent / "data" / "behaviour_digests.json").read_text())
CASES = [(rec, method) for rec in EXPECTED for method in digest.METHODS]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return digest.make_recordings(tmp_path_factory.mktemp("recordings"))


@pytest.mark.parametrize(("recording", "method"), CASES, ids=[f"{r}-{m}".replace(" ", "_") for r, m in CASES])
def test_outputs_equal_the_digests_made_before_the_redesign(recording: str, method: str, recordings: dict[str, Path],
                                                            tmp_path: Path) -> None:
    """Every artefact of a run digests to what the pre-redesign tree wrote for the same recording and method."""
    if recording not in recordings:
        pytest.skip(f"real capture not available: {digest.JAEMIN_A}")
    got = digest.digest_run(recordings[recording], method, tmp_path / "out")
    assert got == EXPECTED[recording][method]


def _rewrite(src: Path, dst: Path, *, flip_topic: str | None) -> Path:
    """`src`'s messages into a new MCAP, one byte of the first `flip_topic` message flipped."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with src.open("rb") as f, dst.open("wb") as g:
        w = Writer(g, compression=CompressionType.NONE)
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
            data = message.data
            if channel.topic == flip_topic:
                data, flip_topic = data[:20] + bytes([data[20] ^ 1]) + data[21:], None
            w.add_message(channels[channel.id], message.log_time, data, message.publish_time, message.sequence)
        w.finish()
    return dst


def test_the_digest_sees_a_changed_value(recordings: dict[str, Path], tmp_path: Path) -> None:
    """One flipped bit in one archived message, or one changed track row, changes the digest."""
    out = tmp_path / "out"
    digest.digest_run(recordings["os1-32 mcap"], "voting", out)
    same = digest.archive_digest(_rewrite(out / "run.mcap", tmp_path / "same.mcap", flip_topic=None))
    assert same == digest.archive_digest(_rewrite(out / "run.mcap", tmp_path / "same2.mcap", flip_topic=None))
    assert same != digest.archive_digest(_rewrite(out / "run.mcap", tmp_path / "flip.mcap", flip_topic="/rrtrack/tracks"))
    rows = (out / "tracks.csv").read_text()
    (out / "tracks.csv").write_text(rows.replace(",", ";", 1))
    assert hashlib.sha256((out / "tracks.csv").read_bytes()).hexdigest() != EXPECTED["os1-32 mcap"]["voting"]["tracks.csv"]
