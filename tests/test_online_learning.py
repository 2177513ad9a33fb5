"""The online-SVM method learns from its tracker: held-out F1 rises round by round from a 10-cluster seed."""

from __future__ import annotations

import numpy as np
import pytest

from rrtrack import config as config_mod
from rrtrack.eval.match import DetectionScore
from rrtrack.methods.svm import SvmMethod, load_seed
from rrtrack.sim.cases import build_case
from rrtrack.sim.sensors import os1_32
from rrtrack.sim.simulate import simulate
from rrtrack.sim.svm_seed import labelled_clusters
from rrtrack.stages.svm import PersonSvm


def _f1(model: PersonSvm, x: np.ndarray, y: np.ndarray) -> DetectionScore:
    p = model.is_person(x)
    return DetectionScore(int((p & (y == 1)).sum()), int((p & (y == 0)).sum()), int((~p & (y == 1)).sum()))


@pytest.fixture(scope="module")
def learned() -> tuple[SvmMethod, list[int]]:
    """25 s of two people walking (case 4, seed 1), learning in rounds of 5 + 5."""
    cfg = config_mod.load(overrides={"learning": {"round_positives": 5, "round_negatives": 5}})
    pipe = SvmMethod(cfg)
    sizes = []
    for sim in simulate(build_case("case4", os1_32(), seed=1, duration_s=25)):
        result = pipe.process(sim.frame)
        step = result.svm.learning if result.svm is not None else None
        if step is not None and step.training is not None:
            sizes.append(step.training.total_samples)
    return pipe, sizes


def test_seed_is_at_most_ten_labelled_clusters() -> None:
    """The bundled seed: 5 person + 5 non-person clusters, 61 Table I values each."""
    x, y = load_seed()
    assert x.shape == (10, 61) and int(y.sum()) == 5


def test_retrained_svm_f1_rises_round_by_round_on_held_out_frames(learned: tuple[SvmMethod, list[int]]) -> None:
    """Rounds after the seed come from the P-N experts alone; each round's model scores better on other scenes."""
    pipe, sizes = learned
    bank = pipe.learner.bank
    assert sizes[0] == 10 and len(sizes) >= 3, f"expected the seed and at least two retrainings, got {sizes}"
    assert pipe.learner.history.trainings[0].total_samples == 10  # the seed round, on the first scan's record
    sources = {s.source for s in bank.sources[10:]}
    assert sources <= {"p_expert", "n_expert"} and sources
    # Held out: other cases, other seeds -- crouching, jumping, a trolley, a door (sim point labels).
    held = labelled_clusters("case3", frames=range(5, 400, 7), seed=2) + labelled_clusters(
        "non_person_motion", frames=range(5, 300, 9), seed=3)
    x = np.array([h[3] for h in held])
    y = np.array([h[1] for h in held])
    assert 50 < y.sum() < len(y) - 30
    scores = [_f1(PersonSvm(pipe.config.svm).fit(bank.X[:n], bank.y[:n]), x, y) for n in sizes]
    f1 = [s.f1 for s in scores]
    # measured: seed 0.61, then 0.92, 0.93 (deterministic: seeded simulation and SVM)
    assert f1[1] > f1[0] + 0.2, f1
    assert all(b >= a - 0.01 for a, b in zip(f1[1:], f1[2:])), f1
    assert f1[-1] >= 0.85, f1
