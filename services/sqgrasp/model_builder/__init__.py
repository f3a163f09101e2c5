"""Model building: RGB images of an object -> radiance field (torch) -> metric mesh.

``build.build_model`` is the entry point; camera poses come with the images or from
pycolmap (``poses.estimate_poses``); ``render`` makes synthetic views for tests and the
evaluation harness.
"""
