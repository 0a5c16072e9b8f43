"""Fiducial perception: ArUco markers in head-camera RGB-D frames -> object poses in the torso frame.

Modules: ``config`` (typed config and marker maps), ``detect`` (decode, detect, PnP + depth
refinement), ``fuse`` (markers -> objects), ``track`` (temporal filter), ``pipeline`` (the
whole chain, pure), ``synthetic`` (rendered test scenes with exact ground truth),
``__main__`` (the bus service).
"""
