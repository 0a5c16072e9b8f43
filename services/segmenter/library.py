"""Skill library: learned AR skills saved as JSON, and segmentation against frozen skills.

A library holds, per skill, its AR parameters (A (D, D*r), or (D, D*r + 1) for affine AR
skills, Sigma (D, D)) and how many library sequences used it, plus the number of library
sequences, the AR order, whether the skills have an intercept, the data dim (and which input
dims it kept when some were constant) and optionally the per-arm normalisation. Segmenting new sequences against it freezes those
skills (recognised by their fixed theta, never re-estimated) while new skills can still be
born (the paper's experiment 2). JSON only, no pickle.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.segmenter.bparhmm import FrozenSkills, SamplerConfig, SegmentationResult, fit
from services.segmenter.bparhmm.config import ar_regressors
from services.segmenter.errors import LibraryError

logger = logging.getLogger(__name__)

LIBRARY_VERSION = "1.0"


@dataclass(frozen=True)
class Skill:
    """One AR skill: y_t = A x_t + N(0, Sigma); usage = library sequences that own it."""

    skill_id: str
    A: np.ndarray
    Sigma: np.ndarray
    usage: int


@dataclass(frozen=True)
class SkillLibrary:
    """A set of skills for one arm (or one data stream)."""

    skills: tuple[Skill, ...]
    order: int
    dim: int
    n_sequences: int
    normaliser: dict | None = None
    meta: dict = field(default_factory=dict)
    intercept: bool = False
    #: the input dims the skills model (the others were constant in the library's data and
    #: dropped); None: every dim. ``dim`` counts the kept ones.
    kept_dims: tuple[int, ...] | None = None

    @property
    def regressors(self) -> int:
        """Columns of every skill's A: D * r lags, plus 1 with an intercept."""
        return ar_regressors(self.dim, self.order, self.intercept)

    def frozen(self) -> FrozenSkills:
        """The skills as the sampler's frozen features."""
        if not self.skills:
            P = self.regressors
            return FrozenSkills(A=np.zeros((0, self.dim, P)), Sigma=np.zeros((0, self.dim, self.dim)),
                                usage=np.zeros(0), n_sequences=self.n_sequences, ids=())
        return FrozenSkills(
            A=np.stack([s.A for s in self.skills]), Sigma=np.stack([s.Sigma for s in self.skills]),
            usage=np.array([float(max(s.usage, 1)) for s in self.skills]),
            n_sequences=max(self.n_sequences, 1), ids=tuple(s.skill_id for s in self.skills))

    def to_json(self) -> dict:
        return {
            "version": LIBRARY_VERSION, "order": self.order, "dim": self.dim, "intercept": self.intercept,
            "n_sequences": self.n_sequences, "normaliser": self.normaliser, "meta": self.meta,
            "kept_dims": None if self.kept_dims is None else list(self.kept_dims),
            "skills": [{"id": s.skill_id, "A": s.A.tolist(), "Sigma": s.Sigma.tolist(), "usage": s.usage}
                       for s in self.skills],
        }

    @classmethod
    def from_json(cls, d: dict) -> "SkillLibrary":
        try:
            major = str(d["version"]).split(".")[0]
            if major != LIBRARY_VERSION.split(".")[0]:
                raise LibraryError(f"library version {d['version']} is not compatible with {LIBRARY_VERSION}")
            order, dim = int(d["order"]), int(d["dim"])
            intercept = d.get("intercept", False)
            if not isinstance(intercept, bool):
                raise LibraryError(f"'intercept' must be true or false, not {intercept!r}")
            P = ar_regressors(dim, order, intercept)
            skills = []
            for s in d["skills"]:
                A = np.asarray(s["A"], float)
                Sigma = np.asarray(s["Sigma"], float)
                if A.shape != (dim, P) or Sigma.shape != (dim, dim):
                    raise LibraryError(f"skill {s['id']}: A {A.shape} / Sigma {Sigma.shape} do not fit "
                                       f"dim {dim}, order {order}, intercept {intercept}")
                if not (np.all(np.isfinite(A)) and np.all(np.isfinite(Sigma))):
                    raise LibraryError(f"skill {s['id']}: non-finite parameters")
                try:
                    np.linalg.cholesky(0.5 * (Sigma + Sigma.T))
                except np.linalg.LinAlgError:
                    raise LibraryError(f"skill {s['id']}: Sigma is not positive definite") from None
                skills.append(Skill(skill_id=str(s["id"]), A=A, Sigma=0.5 * (Sigma + Sigma.T), usage=int(s["usage"])))
            kept = d.get("kept_dims")
            if kept is not None and len(kept) != dim:
                raise LibraryError(f"kept_dims lists {len(kept)} dims, the skills have {dim}")
            return cls(skills=tuple(skills), order=order, dim=dim, n_sequences=int(d["n_sequences"]),
                       normaliser=d.get("normaliser"), meta=dict(d.get("meta") or {}), intercept=intercept,
                       kept_dims=None if kept is None else tuple(int(k) for k in kept))
        except (KeyError, TypeError, ValueError) as exc:
            raise LibraryError(f"malformed skill library: {exc}") from None

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> "SkillLibrary":
        try:
            return cls.from_json(json.loads(Path(path).read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise LibraryError(f"{path}: cannot read skill library ({exc})") from None


def library_from_result(result: SegmentationResult, *, previous: SkillLibrary | None = None,
                        normaliser: dict | None = None) -> SkillLibrary:
    """Skills of a segmentation: recognised library skills keep their id and parameters (usage
    grows), new skills get fresh ids 'skill-<n>'. Skills of the previous library that were not
    used this time are kept unchanged. Dims the result dropped as constant stay dropped
    (``kept_dims``): sequences segmented against the library lose them too."""
    kept = tuple(result.kept_dims) if result.dropped_dims else None
    if previous is not None and result.dropped_dims:
        raise LibraryError("a segmentation against a library cannot drop dims (the library's skills model them)")
    n_new = len(result.labels)
    prev = {s.skill_id: s for s in (previous.skills if previous else ())}
    used: dict[str, Skill] = {}
    next_id = 1 + max([int(k.split("-")[1]) for k in prev if k.startswith("skill-") and k.split("-")[1].isdigit()] or [0])
    for f in result.features:
        if f.library_id is not None:
            old = prev[f.library_id]
            used[old.skill_id] = Skill(old.skill_id, old.A, old.Sigma, old.usage + len(f.owners))
        else:
            sid = f"skill-{next_id}"
            next_id += 1
            used[sid] = Skill(sid, f.A.copy(), f.Sigma.copy(), len(f.owners))
    skills = [used.get(sid, s) for sid, s in prev.items()] + [s for sid, s in used.items() if sid not in prev]
    D = result.features[0].A.shape[0] if result.features else (previous.dim if previous else 0)
    if previous is not None and previous.intercept != result.config.intercept:
        raise LibraryError(f"library skills have intercept {previous.intercept}, the result {result.config.intercept}")
    return SkillLibrary(skills=tuple(skills), order=result.config.order, dim=D, intercept=result.config.intercept,
                        n_sequences=(previous.n_sequences if previous else 0) + n_new,
                        normaliser=normaliser if normaliser is not None else (previous.normaliser if previous else None),
                        kept_dims=kept if kept is not None else (previous.kept_dims if previous else None))


def segment_with_library(sequences, library: SkillLibrary, config: SamplerConfig | None = None,
                         seed: int = 0, **fit_kwargs) -> SegmentationResult:
    """Segment new sequences against the frozen skills of ``library`` (new skills may appear).

    ``result.features[i].library_id`` names the recognised skill, or is None for a new one.
    """
    config = config or SamplerConfig(order=library.order, intercept=library.intercept)
    if config.order != library.order:
        raise LibraryError(f"library has AR order {library.order}, config asks for {config.order}")
    if config.intercept != library.intercept:
        raise LibraryError(f"library skills have intercept {library.intercept}, config asks for {config.intercept}")
    if library.kept_dims is not None:
        dims = list(library.kept_dims)
        sequences = [np.asarray(y, float)[:, dims] for y in sequences]
    return fit(sequences, config, seed, library=library.frozen(), **fit_kwargs)
