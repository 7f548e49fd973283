"""Super-resolution as the front end of a low-resolution grasp camera (notebook ``07_sr_for_grasping``).

The thesis joins its chapters with one argument: a grasp camera is small and low-resolution, SR should let
the detector work from its images. This package measures it: low-resolution cameras (:mod:`.cameras`), the
ways back to 360 (:mod:`.front_ends`, with the SR modules of 04 (:mod:`.photo_sr`) and modules trained on
rendered scenes (:mod:`.rendered_sr`)), a detector trained at the low resolution (:mod:`.lowres_detector`),
per-image outcomes (:mod:`.outcomes`), the verdict rule (:mod:`.verdicts`), the table (:mod:`.tables`), the
robot check (:mod:`.robot_check`) and the figure (:mod:`.figure`).
"""
