"""Small helpers every scene uses to turn arrays into the JSON the page draws.

Kept apart from :mod:`incremp.web.scenes` so that a scene module (e.g. :mod:`incremp.web.arm`)
can use them without importing the scene registry, which imports the scenes (no import cycle).
"""

from __future__ import annotations

import numpy as np

from incremp.core.model import ContextualModel

#: Decimals kept in the JSON sent to the page (0.1 mm / 1e-4 units is far below a pixel).
DECIMALS = 4


def rounded(a) -> list:
    """``a`` as nested lists of floats rounded to :data:`DECIMALS`."""
    return np.round(np.asarray(a, dtype=float), DECIMALS).tolist()


def prior_distribution(model: ContextualModel, n_steps: int):
    """``p(tau)`` (eqs. 7-9): the model's own ``trajectory_prior`` (a mixture: its largest part)."""
    return model.trajectory_prior(n_steps)
