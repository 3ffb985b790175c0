"""MHP: the paper's mesh-based human pose generator (optional extra ``rumpl_ros[mhp]``).

CMU motion -> posed anny body mesh (``cmu_mb`` rig) -> COCO-17 3D ground truth
from the mesh's keypoint regressor -> renders from cameras of the lifter's scene
sampler -> MediaPipe pose on a person crop -> stored 2D-3D pairs (``shards``).
The error bank fitted from those pairs (``rumpl_ros.synth.error_bank``) lets
the lifter's on-the-fly generator draw realistic detector errors without
rendering.

Only :mod:`.shards`, :mod:`.raster` and :mod:`.posing` are importable without the
extra (numpy only); :mod:`.body`, :mod:`.detector` and :mod:`.generate` need
``anny`` and ``mediapipe`` (see :mod:`.extra`). Frames and units: world REP-103
(x forward, y left, z up), metres; camera optical frame (x right, y down,
z forward); pixels with the origin at the top-left pixel's centre (OpenCV).
"""
