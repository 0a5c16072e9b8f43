"""The grounded finite-state automaton of a task (paper 4.2.2, docs/algorithms.md section 8). Pure logic, no I/O.

- :mod:`.construction`: segments of both arms in time order, one node per (arm, label), transitions
- :mod:`.splitting`: node splitting by frames, successors and a KS test on segment lengths
- :mod:`.observation`: observations (both tools, grippers, objects) in one normalised feature space
- :mod:`.classifier`: nearest-neighbour transition classifiers and exemplar choice
- :mod:`.learned`: all of the above from a segmentation and its demonstrations (Algorithm 2, step 4)
- :mod:`.export`: the automaton as a ``TaskFSA`` message and a Graphviz drawing
"""
