"""The skill library through the segmenter's pipeline (paper 3.3.2), on a constructed set: a
segmented session frozen as a library, one new demonstration recognised against it."""

import numpy as np
import pytest

from schemas import messages as m
from services.segmenter.bparhmm import SamplerConfig
from services.segmenter.config import PreprocessConfig
from services.segmenter.library import SkillLibrary
from services.segmenter.pipeline import segment_and_build_library, segment_demonstrations

HOME = np.array([0.3, 0.4, 0.1])
TOP_DOWN = np.array([0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)])  # tool x down
SAMPLER = SamplerConfig(chains=2, iterations=150, workers=1, sigma_prior="niekum", nu0_extra=4.0)
#: the constructed skills differ in a wrist turn: the rotation-vector features (docs/algorithms.md section 2)
PREPROCESS = PreprocessConfig(orientation="rotation_vector")


def _smooth(n):
    return 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n))


def _yawed(yaw):
    """TOP_DOWN turned by ``yaw`` about the torso's z (Hamilton product, x y z w)."""
    x, y, z, w = 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)
    a, b, c, d = TOP_DOWN
    return np.array([w * a + x * d + y * c - z * b, w * b - x * c + y * d + z * a, w * c + x * b - y * a + z * d,
                     w * d - x * a - y * b - z * c])


def _demo(k, rng, *, name=None):
    """Reach above the block (position only), turn the wrist there (orientation only, about 1.2
    rad), close the gripper (gripper only), return home (position only). Phases in ``phases``."""
    block = np.array([0.6, 0.0, -0.1]) + rng.uniform(-0.1, 0.1, 3) * [1, 1, 0]
    above = block + [0.0, 0.0, 0.08]
    n_reach, n_turn, n_grip, n_home = 28 + k, 14 + k % 3, 10, 27 + k
    pos = np.vstack([HOME + (above - HOME) * _smooth(n_reach)[:, None], np.tile(above, (n_turn + n_grip, 1)),
                     above + (HOME - above) * _smooth(n_home)[:, None]])
    yaw = np.concatenate([np.zeros(n_reach), 1.2 * _smooth(n_turn), np.full(n_grip + n_home, 1.2)])
    grip = np.concatenate([np.full(n_reach + n_turn, 0.08), 0.08 * (1 - _smooth(n_grip)), np.zeros(n_home)])
    pos = pos + rng.normal(0, 2e-4, pos.shape)
    T = pos.shape[0]
    quat = np.stack([_yawed(a) * (-1) ** t for t, a in enumerate(yaw)])  # either sign
    quat += rng.normal(0, 2e-5, quat.shape)  # the tracking's jitter: no channel is exactly constant
    arm = np.column_stack([pos, quat / np.linalg.norm(quat, axis=1, keepdims=True), grip])
    other = np.tile([0.3, -0.4, 0.1, 0, 0, 0, 1, 0.0], (T, 1))
    demo = m.Demonstration(
        stamp_ns=0, demo_id=name or f"d{k}", start_ns=0, end_ns=T * 100_000_000,
        times_ns=[i * 100_000_000 for i in range(T)], left=arm.tolist(), right=other.tolist(), active_arm=["left"] * T,
        object_poses={"block": [[*block, 0, 0, 0, 1]] * T},
    )
    ends = np.cumsum([n_reach, n_turn, n_grip, n_home])
    phases = list(zip(("reach", "turn", "grip", "home"), np.concatenate([[0], ends[:-1]]), ends))
    return demo, phases


def _phase_skills(ds: m.DemoSegmentation, phases) -> list[tuple[int, str | None]]:
    """(label, frame) of the segment covering most of each phase."""
    owner = np.empty(len(ds.labels), int)
    for k, s in enumerate(ds.segments):
        owner[s.start:s.end] = k
    out = []
    for _name, a, b in phases:
        seg = ds.segments[int(np.bincount(owner[a:b]).argmax())]
        out.append((seg.label, seg.frame))
    return out


@pytest.fixture(scope="module")
def library():
    rng = np.random.default_rng(11)
    made = [_demo(k, rng) for k in range(4)]
    seg, libraries = segment_and_build_library([d for d, _ in made], sampler=SAMPLER, preprocess=PREPROCESS, seed=3,
                                                chain_choice="framed")
    return made, seg, libraries


def test_the_session_becomes_a_library_of_its_skills(library, tmp_path):
    made, seg, libraries = library
    lib = libraries["left"]
    labels = {s.label for d in seg.demos for s in d.segments}
    assert [s.skill_id for s in lib.skills] == [f"skill-{k + 1}" for k in range(len(lib.skills))]
    assert len(lib.skills) == len(labels) >= 2, "one skill per label"
    assert lib.dim == 5, "position, the yaw (the other rotation components are jitter), gripper"
    ex = lib.meta["exemplars"]
    assert ex["frame_names"] == ["torso", "block"]
    assert len(ex["labels"]) == sum(len(d.segments) for d in seg.demos)
    lib.save(tmp_path / "lib.json")
    assert SkillLibrary.load(tmp_path / "lib.json").meta == lib.meta
    # each phase is one skill in every demonstration of the session, reach and home told apart by frame
    per_phase = [_phase_skills(ds, phases) for ds, (_d, phases) in zip(seg.demos, made)]
    assert all(p == per_phase[0] for p in per_phase), per_phase
    frames = [f for _, f in per_phase[0]]
    assert frames[0] == "block" and frames[-1] == "torso"


def test_a_new_demonstration_is_recognised_skill_by_skill(library):
    made, seg, libraries = library
    expected = _phase_skills(seg.demos[0], made[0][1])
    new, phases = _demo(7, np.random.default_rng(99), name="new")
    out = segment_demonstrations([new], sampler=SAMPLER, preprocess=PREPROCESS, seed=3, libraries=libraries,
                                 chain_choice="framed")
    assert out.library_skills == {"left": len(libraries["left"].skills)}
    (ds,) = out.demos
    assert all(s.label < out.library_skills["left"] for s in ds.segments), "no new skill: every segment is a library skill"
    assert _phase_skills(ds, phases) == expected, "the same library skill and frame as in the library's demonstrations"
    assert all(s.frame is not None for s in ds.segments), "one demonstration, yet every segment has a frame (the library's exemplars)"
