"""Shared data of the synthetic-data tests (imported as a plain module: ``test/synth`` is on ``sys.path``)."""

from __future__ import annotations

import numpy as np

#: A standing person facing +x (REP-103), left on +y, metres, COCO-17 order.
STANDING = np.array(
    [
        [0.10, 0.00, 1.62],
        [0.08, 0.03, 1.65],
        [0.08, -0.03, 1.65],
        [0.00, 0.07, 1.62],
        [0.00, -0.07, 1.62],
        [0.00, 0.19, 1.42],
        [0.00, -0.19, 1.42],
        [0.00, 0.22, 1.12],
        [0.00, -0.22, 1.12],
        [0.05, 0.24, 0.86],
        [0.05, -0.24, 0.86],
        [0.00, 0.10, 0.92],
        [0.00, -0.10, 0.92],
        [0.02, 0.10, 0.50],
        [0.02, -0.10, 0.50],
        [0.00, 0.10, 0.08],
        [0.00, -0.10, 0.08],
    ]
)
