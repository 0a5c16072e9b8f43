"""Reading a written .rrd back with the Rerun SDK's own reader (``rerun.chunk.RrdReader``), for
the viewer tests: which entities hold which components at which ``sim_time``, and the transform
graph they describe (static URDF origins, joint transforms, entity-path transforms), composed
the way Rerun composes it (``parent_from_child``, named and implicit ``tf#/...`` frames)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

TIMELINE = "sim_time"


@dataclass
class Row:
    """One logged row: its sim time (ns; None for static data) and its components by name."""

    time_ns: int | None
    values: dict[str, object]


@dataclass
class Rrd:
    path: Path
    application_id: str
    recording_id: str
    blueprints: int
    rows: dict[str, list[Row]] = field(default_factory=lambda: defaultdict(list))

    @classmethod
    def read(cls, path: Path) -> "Rrd":
        reader = RrdReader(path)
        recordings = reader.recordings()
        assert len(recordings) == 1, recordings
        out = cls(Path(path), recordings[0].application_id, recordings[0].recording_id, len(reader.blueprints()))
        for chunk in reader.stream():
            batch = chunk.to_record_batch()
            names = [n for n in batch.schema.names if ":" in n]
            columns = {n: batch.column(n).to_pylist() for n in names}
            times = batch.column(TIMELINE).cast("int64").to_pylist() if TIMELINE in batch.schema.names else [None] * batch.num_rows
            for i in range(batch.num_rows):
                values = {n: columns[n][i] for n in names if columns[n][i] is not None}
                out.rows[chunk.entity_path].append(Row(None if chunk.is_static else times[i], values))
        for rows in out.rows.values():
            rows.sort(key=lambda r: -1 if r.time_ns is None else r.time_ns)
        return out

    def entities(self) -> set[str]:
        return set(self.rows)

    def times(self, entity: str, component: str) -> list[int]:
        """The sim times (ns) at which ``entity`` got ``component``."""
        return [r.time_ns for r in self.rows.get(entity, []) if component in r.values and r.time_ns is not None]

    def latest(self, entity: str, component: str, time_ns: int) -> object | None:
        """``component`` of ``entity`` as of ``time_ns`` (latest-at; static data counts)."""
        value = None
        for r in self.rows.get(entity, []):
            if r.time_ns is not None and r.time_ns > time_ns:
                break
            if component in r.values:
                value = r.values[component]
        return value

    # ------------------------------------------------------------------ transforms

    def frame_edges(self, time_ns: int) -> dict[str, tuple[str, np.ndarray]]:
        """child frame -> (parent frame, (4, 4) parent_from_child) as of ``time_ns``: transforms
        with named frames (any entity), then the entity-path transforms (``tf#/<path>``)."""
        edges: dict[str, tuple[str, np.ndarray]] = {}
        # static rows first (the URDF's joint origins), then the temporal ones in time order:
        # a transform logged later for a child frame, on any entity, overrides its static one
        rows_in_order = sorted(
            ((entity, r) for entity, rows in self.rows.items() for r in rows if r.time_ns is None or r.time_ns <= time_ns),
            key=lambda item: -1 if item[1].time_ns is None else item[1].time_ns,
        )
        for entity, r in rows_in_order:
            if "Transform3D:translation" not in r.values and "Transform3D:quaternion" not in r.values:
                continue
            children = r.values.get("Transform3D:child_frame")
            parents = r.values.get("Transform3D:parent_frame")
            translations = r.values.get("Transform3D:translation") or [[0.0, 0.0, 0.0]]
            quaternions = r.values.get("Transform3D:quaternion") or [[0.0, 0.0, 0.0, 1.0]]
            if children:
                for k, child in enumerate(children):
                    edges[child] = (parents[k], _matrix(translations[k], quaternions[k]))
            else:
                parent = "tf#" + (entity.rsplit("/", 1)[0] or "/")
                edges["tf#" + entity] = (parent, _matrix(translations[0], quaternions[0]))
        return edges

    def root_from(self, frame: str, time_ns: int, root: str = "tf#/") -> np.ndarray:
        """(4, 4) ``root``_from_``frame`` by walking parents; implicit frames ``tf#/a/b`` without a
        transform of their own hang on their parent path with the identity."""
        edges = self.frame_edges(time_ns)
        out = np.eye(4)
        seen = set()
        while frame != root:
            assert frame not in seen, f"cycle through {frame}"
            seen.add(frame)
            if frame in edges:
                parent, matrix = edges[frame]
            elif frame.startswith("tf#/"):
                parent, matrix = "tf#" + (frame[3:].rsplit("/", 1)[0] or "/"), np.eye(4)
            else:
                raise AssertionError(f"frame {frame!r} has no parent: not connected to {root}")
            out = matrix @ out
            frame = parent
        return out


def _matrix(translation, quaternion) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(np.asarray(quaternion, float)).as_matrix()
    out[:3, 3] = translation
    return out
