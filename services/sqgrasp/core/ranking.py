"""How the nearest-grasp query scores a grasp: the weight and the ranking, checked in one place.

score = translation [m] + rotation_weight [m/rad] x angle [rad], where the angle is

- ``"pose"``: the geodesic angle between the gripper and the grasp (``rotation_distance``);
- ``"arm"``: the turn of the Spot wrist (``wrist_rotation``): the tilt of the approach axis
  plus the roll about it, as the arm turns the hand (``core.grasp_query``).

Kept apart from ``grasp_query`` (which loads the compiled kernels) so the API layer checks a
request without them.
"""

from __future__ import annotations

import math

from .errors import InvalidInput

#: Metres of translation one radian of rotation is worth. Chosen on the evaluation
#: (README, "Ranking"): 0.1 m/rad makes a 90 degree turn of the wrist cost as much as
#: moving the hand 16 cm.
DEFAULT_ROTATION_WEIGHT_M_PER_RAD = 0.1
#: Ranking names, the default first.
RANKINGS: tuple[str, ...] = ("pose", "arm")
DEFAULT_RANKING = RANKINGS[0]


def check_ranking(rotation_weight: float | None, ranking: str | None) -> tuple[float, str]:
    """The weight [m/rad] and ranking name a query uses (None: the defaults).

    Raises InvalidInput naming a weight that is not a finite number >= 0 or an unknown
    ranking.
    """
    if rotation_weight is None:
        w = DEFAULT_ROTATION_WEIGHT_M_PER_RAD
    else:
        try:
            w = float(rotation_weight)
        except (TypeError, ValueError):
            w = math.nan
    if not (math.isfinite(w) and w >= 0.0):
        raise InvalidInput(f"rotation_weight must be finite and >= 0, got {rotation_weight!r}")
    name = DEFAULT_RANKING if ranking is None else ranking
    if name not in RANKINGS:
        raise InvalidInput(f"ranking must be one of {list(RANKINGS)}, got {ranking!r}")
    return w, name
