"""Reading a Rerun recording (.rrd) back with the Rerun SDK's reader, for tests of what the
viewer wrote: per entity path, its rows (sim time and the components logged)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
from rerun.chunk import RrdReader


@dataclass
class Entity:
    """The rows logged to one entity path: ``sim_time_ns`` per row (``None`` when logged
    without it) and ``components['Archetype:field']`` the row's value (``None`` when absent)."""

    sim_time_ns: list[int | None] = field(default_factory=list)
    components: dict[str, list[Any]] = field(default_factory=dict)

    def values(self, component: str) -> list[Any]:
        """Every non-empty value logged for ``component``, in row order."""
        return [v for v in self.components.get(component, []) if v is not None]


@dataclass
class Recording:
    application_id: str
    recording_id: str
    entities: dict[str, Entity]


def read_rrd(path: str | Path) -> Recording:
    """The first recording store of ``path``, entity paths without their leading ``/``
    (the recording's own ``__properties`` left out)."""
    reader = RrdReader(path)
    stores = reader.recordings()
    if not stores:
        raise AssertionError(f"{path} holds no recording store")
    entities: dict[str, Entity] = {}
    for chunk in reader.stream(store=stores[0]):
        name = chunk.entity_path.lstrip("/")
        if name.startswith("__"):
            continue
        batch = chunk.to_record_batch()
        entity = entities.setdefault(name, Entity())
        rows = batch.num_rows
        before = len(entity.sim_time_ns)
        if "sim_time" in batch.schema.names:
            entity.sim_time_ns += batch.column("sim_time").cast(pa.int64()).to_pylist()
        else:
            entity.sim_time_ns += [None] * rows
        for col_name in batch.schema.names:
            if ":" not in col_name:  # row id and index columns
                continue
            values = entity.components.setdefault(col_name, [None] * before)
            values += batch.column(col_name).to_pylist()
        for values in entity.components.values():  # components this chunk did not carry
            values += [None] * (before + rows - len(values))
    store = stores[0]
    return Recording(application_id=store.application_id, recording_id=store.recording_id, entities=entities)
