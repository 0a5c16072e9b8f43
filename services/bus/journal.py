"""A small JSON file a service keeps so that, restarted by `lfd up`'s supervisor mid-session,
it can pick up where it can (the segmenter's request in flight, the planner's replay).

Only with ``$LFD_STATE_DIR`` (the supervisor sets it, one folder per `lfd up`): without it
(tests, ``lfd replay --into``) nothing is kept and a service's outputs stay a function of its
ordered inputs alone. Writes are atomic (a temporary file renamed over the old one).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


class Journal:
    def __init__(self, service: str, state_dir: Path | None = None) -> None:
        directory = state_dir if state_dir is not None else (Path(os.environ["LFD_STATE_DIR"]) if os.environ.get("LFD_STATE_DIR") else None)
        self.path = directory / f"{service}.json" if directory is not None else None

    @property
    def enabled(self) -> bool:
        return self.path is not None

    def load(self) -> dict[str, Any]:
        if self.path is None:
            return {}
        try:
            doc = json.loads(self.path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            log.warning("ignoring the unreadable journal %s: %s", self.path, exc)
            return {}
        return doc if isinstance(doc, dict) else {}

    def save(self, doc: dict[str, Any]) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc))
        tmp.replace(self.path)
