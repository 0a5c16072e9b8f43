"""Progress bars (tqdm, on stderr) for the long steps a person waits for at the command line."""

from __future__ import annotations

import sys

from tqdm import tqdm

from schemas import messages as m


class SegmenterProgressBar:
    """One bar per arm's sampling, fed the segmenter's progress messages; the other phases
    (preprocessing, frames, done, failed) are printed as lines with what they say."""

    def __init__(self, *, file=sys.stderr) -> None:
        self.file = file
        self._bar: tqdm | None = None
        self._arm: str | None = None

    def update(self, msg: m.SegmenterProgress) -> None:
        if msg.phase == "sampling" and msg.total_iterations:
            if self._bar is None or msg.detail != self._arm:
                self.close()
                self._arm = msg.detail
                self._bar = tqdm(total=msg.total_iterations, desc=f"  segmenter: sampling ({msg.detail} arm)", unit="sweep", file=self.file)
            self._bar.update(msg.iteration - self._bar.n)
            return
        self.close()
        counts = f" {msg.iteration}/{msg.total_iterations}" if msg.total_iterations else ""
        tqdm.write(f"  segmenter: {msg.phase}{counts} {msg.detail}".rstrip(), file=self.file)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
