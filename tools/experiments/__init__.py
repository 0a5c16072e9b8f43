"""The paper's experiments on the real stack, registered by name: ``lfd experiment NAME``.

Each experiment module gives ``DESCRIPTION``, ``register(parser)`` (its own arguments, on top
of the common ones of :func:`tools.experiments.harness.add_common_args`) and
``body(harness, args, result)``, which fills the result document as each step finishes.
:func:`tools.experiments.harness.run_experiment` starts the stack, runs the body, takes the
stack down and writes ``result.json`` in the common layout (``trial_results``, each with
``config``, ``success`` and, when it failed, ``reason``; ``trials``; ``successes``).
"""

from __future__ import annotations

#: experiment name -> module (imported only when that experiment runs)
EXPERIMENTS: dict[str, str] = {
    "pick-place": "tools.experiments.pick_place",
    "assembly-fsa": "tools.experiments.assembly_fsa",
    "assembly": "tools.experiments.assembly",
    "library": "tools.experiments.library",
    "whiteboard": "tools.experiments.whiteboard",
    "peg-in-hole": "tools.experiments.peg_in_hole",
}
