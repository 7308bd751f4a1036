"""Balance: support polygon, support phases, CoM retargeting and the LIPM/ZMP balance filter.

Pure numpy; no robot model needed. See each module's docstring for the math.
"""

from nao_imitation_env.balance.com_retarget import (
    NAO_FOOT_EXTENT,
    CoMRetarget,
    FootExtent,
    base_height_ratio,
    human_foot_extent,
    normalized_offset,
    retarget_base_height,
    retarget_com,
)
from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.filter import BalanceFilter, BalanceFilterConfig, BalanceOutput
from nao_imitation_env.balance.lipm import (
    GRAVITY_M_S2,
    capture_point,
    com_acceleration,
    natural_frequency,
    zmp_from_com,
    zmp_from_com_trajectory,
)
from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.support_phase import (
    GateDecision,
    LiftOffGate,
    SupportPhaseConfig,
    SupportPhaseDetector,
    detect_support_phases,
)
from nao_imitation_env.balance.support_polygon import NAO_SOLE, SoleRectangle, SupportPolygon

__all__ = [
    "GRAVITY_M_S2",
    "NAO_FOOT_EXTENT",
    "NAO_SOLE",
    "BalanceFilter",
    "BalanceFilterConfig",
    "BalanceInputError",
    "BalanceOutput",
    "CoMRetarget",
    "FootExtent",
    "GateDecision",
    "LiftOffGate",
    "SoleRectangle",
    "SupportPhase",
    "SupportPhaseConfig",
    "SupportPhaseDetector",
    "SupportPolygon",
    "base_height_ratio",
    "capture_point",
    "com_acceleration",
    "detect_support_phases",
    "human_foot_extent",
    "natural_frequency",
    "normalized_offset",
    "retarget_base_height",
    "retarget_com",
    "zmp_from_com",
    "zmp_from_com_trajectory",
]
