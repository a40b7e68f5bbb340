"""The planners by ``[planner] kind``: the paper's information tree and its ablation
(:mod:`volexplore.planner`), and the two baselines, classic frontier exploration
(:mod:`volexplore.frontier`) and next-best-view exploration (:mod:`volexplore.nbv`).

All of them move by the same motion primitives under the same collision rule
(:class:`volexplore.planner.PrimitiveTree` over the predictor's ``known_free``), see through
the same (reduced) sensor and read only the map.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from .config import Config
from .errors import ConfigError
from .frontier import FrontierPlanner
from .nbv import NBVPlanner
from .planner import Planner, PrimitiveTree, TreePlanner
from .predictor import MeasurementPredictor
from .robot import T_BODY_CAMERA, MotionPrimitive


def _mi_tree(config: Config, predictor: MeasurementPredictor, primitives: tuple[MotionPrimitive, ...],
             planar: bool) -> TreePlanner:
    # The robot radius: trunc_pos adds the safety margin (Sec. VI).
    return TreePlanner(config.planner, primitives, predictor, T_BODY_CAMERA, config.robot.radius, planar=planar)


def _mi_greedy(config: Config, predictor: MeasurementPredictor, primitives: tuple[MotionPrimitive, ...],
               planar: bool) -> TreePlanner:
    # The ablation of the tree: the same information (eq. 22) over one primitive, no horizon extension.
    greedy = dataclasses.replace(config.planner, horizon=1, max_horizon=1)
    return TreePlanner(greedy, primitives, predictor, T_BODY_CAMERA, config.robot.radius, planar=planar)


def _frontier(config: Config, predictor: MeasurementPredictor, primitives: tuple[MotionPrimitive, ...],
              planar: bool) -> FrontierPlanner:
    tree = PrimitiveTree(config.planner, primitives, predictor, config.robot.radius, planar)
    return FrontierPlanner(config.frontier_planner, tree, config.planner.max_nodes)


def _nbv(config: Config, predictor: MeasurementPredictor, primitives: tuple[MotionPrimitive, ...],
         planar: bool) -> NBVPlanner:
    tree = PrimitiveTree(config.planner, primitives, predictor, config.robot.radius, planar)
    return NBVPlanner(config.nbv_planner, tree, T_BODY_CAMERA, seed=config.seed)


#: The planners by ``[planner] kind``: each builder takes (config, predictor, primitives, planar).
PLANNERS: dict[str, Callable[..., Planner]] = {"mi_tree": _mi_tree, "mi_greedy": _mi_greedy,
                                              "frontier": _frontier, "nbv": _nbv}


def build_planner(config: Config, predictor: MeasurementPredictor, primitives: tuple[MotionPrimitive, ...],
                  planar: bool) -> Planner:
    """The planner ``config.planner.kind`` names, over ``predictor`` (the map), moving by
    ``primitives``; ``planar``: the robot lives in the slice plane (2D)."""
    kind = config.planner.kind
    if kind not in PLANNERS:
        raise ConfigError(f"planner.kind must be one of {', '.join(PLANNERS)}, got {kind!r}")
    return PLANNERS[kind](config, predictor, tuple(primitives), planar)
