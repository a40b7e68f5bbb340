"""Typed configuration, loadable from TOML.

Defaults follow the paper where it gives a value (Sec. VI: Kinect noise of eq. 23,
asymmetric truncation with ``trunc_pos`` = robot radius + safety margin and
``trunc_neg`` = two voxels) and otherwise a Kinect-like indoor robot.  Every
TOML table maps to one dataclass; an unknown key or a value of the wrong type is
a :class:`~volexplore.errors.ConfigError` that names it.

The configuration is plain data: this module imports nothing of the algorithm.  Each
component builds itself from its part in its own module: ``build_sensor`` (sensors),
``build_primitives`` (robot), ``build_tsdf`` (tsdf), ``build_predictor`` (predictor),
``build_planner`` (planners), ``build_global_goals`` (frontier).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Kinect depth noise coefficient of eq. (23): sigma(z) = 1.425e-3 z^2 (metres).
KINECT_NOISE_COEFF = 1.425e-3

#: The planners (``[planner] kind``; volexplore.planners.PLANNERS builds each): the paper's
#: information tree (Algorithm 1), its horizon-1 ablation, and the two baselines.
PLANNER_KINDS = ("mi_tree", "mi_greedy", "frontier", "nbv")

#: Defaults that differ between the 2D slice (a row sensor, differential drive) and 3D (a
#: camera, SE(3) primitives).  A key left unset (None) takes its mode's value, resolved where
#: the component is built (:func:`mode_default`) and shown resolved in a run's summary
#: (:meth:`Config.for_mode`).  They are the library's defaults for any map of the mode: a
#: builtin scene's ``explore.toml`` sets only what is specific to it (its sensor, its bounds).
MODE_DEFAULTS = {
    # A row sensor's minimum range: with 0.5 m the robot cannot see the walls of a narrow
    # corridor beside it and never knows them free to pass (5 cm cells).
    "sensor.min_range": {"2d": 0.1, "3d": 0.5},
    # INFOMIN, nats (the paper gives no value): above what re-viewing mapped walls yields along
    # a horizon-3 path, which grows with the planning sensor's rays: 15-200 nats for the row
    # sensor's 80 rays, so that the horizon grows towards unseen space (~5 nats per unseen
    # voxel at sigma0 = 1 m); 1 nat for the camera's 32 x 24 rays (README, Deviations).
    "planner.info_min": {"2d": 200.0, "3d": 1.0},
    # The strict collision rule closes the narrowest doors of a 2D map at 5 cm voxels.
    "planner.strict_clearance": {"2d": False, "3d": True},
    # The wavefront's cell: at 0.2 m a 2D door little wider than the robot has no cell centre
    # that passes the collision rule, and rooms behind it are cut off (Intel seed 1: 74.2 %
    # at 0.2 m, 97.3 % at 0.1 m; README, "Global exploration").  3D keeps 0.2 m (8x the cells).
    "frontier_planner.cell": {"2d": 0.1, "3d": 0.2},
    # The global layer's goal: the first cluster of the tour, or the nearest.  On Intel seeds
    # 0-9 the tour ended every seed at 96.3 % or more (the nearest: seed 2 at 91.9 %); on the
    # office it reached 95.4 % completeness against the nearest's 99.7 % (README, "Global
    # exploration"); with the look-around about the vertical, office seeds 0-2 88.2, 86.0,
    # 98.4 % against 88.2, 98.0, 97.6 % (README, "The start's look-around").
    "frontier.order": {"2d": "tour", "3d": "nearest"},
    # A stall's hand-over held until the global layer's visit ends: office seeds 0-2 98.2-99.4 %
    # completeness (87.8, 97.4, 98.4 % without), ten generated rooms 97.8 against 98.1 %; on the
    # Intel map (seeds 0-3) 96.0, 96.7, 92.6, 97.0 % against 97.6, 96.3, 97.6, 97.0 % (README,
    # "Global exploration"), so 2D keeps the hand-over of before.
    "frontier.hold_visit": {"2d": False, "3d": True},
    # The global layer's viewpoints tested by a ray cast through the map: office seeds 0-2 end by
    # themselves at 567-616 steps with 99.9-100 % completeness; in 2D the circles took 192 steps
    # on average against 171 without it (hallway 295 against 307; Intel seeds 0-1 97.3 and
    # 96.6 % against 97.6 and 96.3 %), so 2D keeps the sight footprint alone (README, "Global
    # exploration").
    "frontier.ray_cast_viewpoints": {"2d": False, "3d": True},
    # The global layer's last tier, viewpoints within the sensor's range for the clusters whose
    # footprint the robot cannot reach: on Intel seeds 0-9 97.17 % on average against 97.04 %
    # without it (within the seeds' spread), but no run ended by itself (4 of 10 without it), so
    # 2D keeps it off (README, "Global exploration").
    "frontier.range_viewpoints": {"2d": False, "3d": True},
    # Frontier voxels a cluster needs to be a goal.  In 3D a cluster of 10 voxels (5 cm) is a
    # few scraps of unseen surface, and the nearest of them kept the whole building's robot
    # wandering among the ones near the ceiling (35 % coverage after 1200 steps against 45 %
    # with 100); with 100 the office seeds 0-2 end by themselves at 395, 418 and 368 steps
    # against 616, 567 and 610, at 99.3, 99.2, 99.3 % completeness against 99.97, 99.92,
    # 99.9 %, and ten generated rooms all end by themselves (2 of 10 with 10) at 99.50 %
    # against 99.53 %.  2D keeps 10: its clusters are cells along a line, not over a surface
    # (100 not measured there; README, "Global exploration").
    "frontier_planner.min_cluster": {"2d": 10, "3d": 100},
    # 2D: once no cluster of min_cluster voxels is reachable, the global layer heads for a
    # smaller one where its look-around would reveal 1 m^2 (the mouth of a corridor, a door
    # seen at a grazing angle), and the run ends after 300 steps in a row with clusters left
    # but none reachable and the map not growing (clusters at the edge of a map file, where
    # no one can see).  Together, with a small cluster's viewpoints the nearest cells that
    # reveal enough: ROS map 2 seeds 0-2 end by themselves at 99.9, 99.9 and 99.4 % (seed 1
    # drove to its 3327-step budget, 99.4 %, without both), and Intel seeds 0-9 96.7 ± 0.4 %
    # (9 of 10 ending by themselves; 97.0 % without both); each alone did not end ROS map 2
    # seed 1, or cost Intel up to 2 points (README, "Global exploration").  3D keeps both
    # off (not measured there).
    "frontier.min_reveal": {"2d": 1.0, "3d": 0.0},
    "frontier.unreachable_steps": {"2d": 300, "3d": None},
    # The cluster a drive heads for stays the goal while no other is nearer by more than this
    # (m along the wavefront).  In 3D the nearest cluster changed at nearly every step between
    # a cranny's floor and its ceiling as the robot climbed towards one and descended towards
    # the other (the building, steps 1545-1725: 0.2 points of coverage in 180 steps).  With the
    # dormant voxels of the ray-cast viewpoints the building (seed 0) had 58.5 % coverage at
    # step 2200 against 57.3 % (48.0 % with this alone), office seeds 0-2 98.9-99.2 % against
    # 99.3 %, ten rooms 99.44 % in 179 steps against 99.53 % in 202 (README, "Global
    # exploration").  2D keeps the nearest of every replan (not measured there).
    "frontier.commit_margin": {"2d": 0.0, "3d": 1.0},
    # The look-around on arrival at a cluster's viewpoint turns only as far as brings the
    # visited part of the cluster into view (FUEL's viewpoint yaw), not a full turn.  Office
    # seeds 0-2 end by themselves in 298, 308, 349 steps at 98.96, 98.88, 99.19 % against 447,
    # 345, 458 at 99.14, 99.15, 98.91 %; ten rooms 99.37 % in 184.5 steps against 99.44 % in
    # 179.2; the building 55.4 / 42.1 % coverage at step 1750 (seeds 0 / 1) against 55.5 /
    # 43.3 % (README, "Global exploration").  2D keeps the full turn: Intel seeds 0-3 96.54
    # against 96.75 % on average with it on, hallway and circles the same.
    "frontier.turn_to_cluster": {"2d": False, "3d": True},
}


def mode_default(value, key: str, planar: bool):
    """``value``, or where it is None the default of ``key`` (:data:`MODE_DEFAULTS`) for the
    2D slice (``planar``) or 3D."""
    return value if value is not None else MODE_DEFAULTS[key]["2d" if planar else "3d"]


#: Depth noise models: ``"kinect"``, ``lambda(z^2) = noise_coeff * z^2`` (eq. 23); ``"constant"``,
#: ``lambda = noise_coeff`` metres at every depth.
NOISE_MODELS = ("kinect", "constant")


@dataclass
class SensorConfig:
    """Depth sensor.  ``kind = "camera"`` (3D) or ``"row"`` (the paper's single depth row, 2D)."""

    kind: str = "auto"  #: "auto": the row sensor for 2D scenes, the camera for 3D scenes
    width: int = 640  #: camera image width (pixels)
    height: int = 480  #: camera image height (pixels)
    hfov_deg: float = 58.0  #: horizontal field of view (Kinect: about 58 x 45 degrees)
    vfov_deg: float = 45.0  #: vertical field of view (camera only)
    num_rays: int = 640  #: rays of the row sensor (one Kinect row)
    min_range: float | None = None  #: closest valid z-depth, m; default: 0.1 (row sensor, 2D), 0.5 (camera, 3D)
    max_range: float = 4.5  #: farthest valid z-depth, m
    noise_coeff: float = KINECT_NOISE_COEFF  #: lambda(z^2) = noise_coeff * z^2 (eq. 23)
    noise_model: str = "kinect"  #: "kinect" (eq. 23) or "constant" (lambda = noise_coeff metres)
    #: resolution factor of the sensor used for prediction; default: 0.05 for the camera
    #: (640 x 480 -> 32 x 24 rays: the band measurements do not depend on the ray count,
    #: only the predicted depth does), 0.125 for the row sensor (640 -> 80 rays)
    planning_scale: float | None = None

    def __post_init__(self) -> None:
        if self.noise_model not in NOISE_MODELS:
            raise ConfigError(f"sensor.noise_model must be one of {', '.join(NOISE_MODELS)}, got {self.noise_model!r}")
        if self.kind not in ("auto", "camera", "row"):
            raise ConfigError(f"sensor.kind must be 'auto', 'camera' or 'row', got {self.kind!r}")
        if self.planning_scale is not None and not 0.0 < self.planning_scale <= 1.0:
            raise ConfigError(f"sensor.planning_scale must be in (0, 1], got {self.planning_scale!r}")


@dataclass
class RobotConfig:
    """The robot body (a sphere in 3D, a disc in 2D)."""

    radius: float = 0.2  #: m
    safety_margin: float = 0.1  #: added to the radius for the positive truncation (Sec. VI), m
    sensor_height: float = 0.5  #: 3D: height of a start given without z, above the scene floor, m

    def __post_init__(self) -> None:
        for name in ("radius", "sensor_height"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"robot.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.safety_margin >= 0:
            raise ConfigError(f"robot.safety_margin must be >= 0, got {self.safety_margin!r}")


@dataclass
class MapConfig:
    """The Gaussian TSDF (Sec. III)."""

    voxel_size: float = 0.05  #: m
    trunc_pos: float | None = None  #: default: robot.radius + robot.safety_margin (Sec. VI)
    trunc_neg: float | None = None  #: default: two voxels (Sec. VI)
    taper_eps: float | None = None  #: epsilon of the variance multiplier (Sec. III-C); default one voxel
    #: smallest incidence factor of the normal-corrected distance (GaussianTSDF's
    #: ``incidence_floor``): the negative band reaches at most trunc_neg / incidence_floor along a ray
    incidence_floor: float = 0.25
    #: store the normal-corrected distance (GaussianTSDF's ``normal_corrected``); default: yes for
    #: mapping in 3D (``volexplore map``), no for exploration and in the 2D slice (eq. 7 as printed)
    normal_corrected: bool | None = None
    block_resolution: int = 8

    def __post_init__(self) -> None:
        if not (isinstance(self.voxel_size, (int, float)) and math.isfinite(self.voxel_size)
                and self.voxel_size > 0):
            raise ConfigError(f"map.voxel_size must be a number > 0, got {self.voxel_size!r}")


@dataclass
class MotionConfig:
    """The motion primitives U (Sec. II): differential drive (v, omega) in 2D (Sec. VI),
    an SE(3) set (forward, climb, descend, yaw, pitch) in 3D."""

    duration: float = 1.0  #: seconds each primitive is held
    #: 2D linear speeds v, m/s (reversing lets the robot back out of tight spots it drove into)
    speeds: list[float] = field(default_factory=lambda: [-0.25, 0.0, 0.5])
    yaw_rates: list[float] = field(default_factory=lambda: [-0.8, 0.0, 0.8])  #: 2D angular rates omega, rad/s
    speed: float = 0.4  #: 3D forward speed, m/s
    climb_rate: float = 0.25  #: 3D vertical speed, m/s
    yaw_rate: float = 0.8  #: 3D yaw rate, rad/s
    pitch_rate: float = 0.35  #: 3D pitch rate, rad/s (looking up and down)

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ConfigError(f"motion.duration must be > 0, got {self.duration!r}")


@dataclass
class ExploreConfig:
    """The explorer loop and its stopping rules."""

    #: planning steps budget; default: scaled with the exploration bounds, ``steps_per_area``
    #: per m^2 (2D) or ``steps_per_volume`` per m^3 (3D).  A run with the global layer ends
    #: by itself when no frontier cluster is left; the budget is a cap.
    max_steps: int | None = None
    steps_per_area: float = 4.2  #: 2D default budget per m^2 of the bounds (Intel: 3533 steps)
    #: 3D default budget per m^3 of the bounds (the bounded office: 811 steps; its runs end by
    #: themselves at 567-616, README "Global exploration"; at 1.25, 406 steps, they never did)
    steps_per_volume: float = 2.5
    #: simulated time budget, s; default none: the step budget, which scales with the bounds, is the cap
    max_sim_time: float | None = None
    stop_info: float = 0.5  #: nats: a replan whose best path is worth less counts as uninformative
    patience: int = 10  #: stop after this many uninformative replans in a row
    start: list[float] | None = None  #: x, y[, z[, yaw]] of the start; default: derived from the scene
    bounds_min: list[float] | None = None  #: exploration bounds (lower corner); default: the scene's box (bounds_from)
    bounds_max: list[float] | None = None  #: exploration bounds (upper corner)
    map_log_every: int = 25  #: log the map images / mesh and the search tree every this many steps
    #: at the start, turn in place (and in 3D tilt up and down) while no motion that moves the
    #: robot is admissible: the collision check never trusts unknown space, and a forward-looking
    #: sensor has not seen the space beside and above its own body (see Agent.look_around)
    look_around: bool = True

    def __post_init__(self) -> None:
        for name in ("max_steps", "patience", "map_log_every"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ConfigError(f"explore.{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("steps_per_area", "steps_per_volume"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"explore.{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_sim_time is not None and not self.max_sim_time > 0:
            raise ConfigError(f"explore.max_sim_time must be > 0 s, got {self.max_sim_time!r}")
        if self.start is not None and not 2 <= len(self.start) <= 4:
            raise ConfigError(f"explore.start must be [x, y], [x, y, z] or [x, y, z, yaw], got {self.start!r}")
        for name in ("bounds_min", "bounds_max"):
            value = getattr(self, name)
            if value is not None and len(value) != 3:
                raise ConfigError(f"explore.{name} must be [x, y, z], got {value!r}")


#: the global layer's goal choices (``frontier.order``)
FRONTIER_ORDERS = ("nearest", "tour")


@dataclass
class FrontierConfig:
    """The global layer of the information planners (see :mod:`volexplore.frontier`): when
    the tree finds at most ``info_min``, or the map stops growing, the goal is the nearest
    frontier cluster's viewpoints (clusters, viewpoints and tries as ``[frontier_planner]``
    sets them); exploration ends when no cluster is left."""

    enabled: bool = True  #: the global layer on; off: the paper's planner alone (``volexplore reproduce``)
    stall_steps: int = 10  #: the robot is stalled when over this many steps ...
    stall_gain: float = 0.002  #: ... the seen cells grew by less than this fraction
    #: once no cluster of ``frontier_planner.min_cluster`` voxels is reachable, a smaller one is
    #: a goal where the look-around on arrival would reveal this much unseen space (m^2 in 2D,
    #: m^3 in 3D; the volumetric gain of its best heading, ray cast through the map); 0: never;
    #: default: 1.0 (2D), 0 (3D), see MODE_DEFAULTS (with the nearest cluster as the goal, 1 m^2
    #: took Intel seed 2 from 91.9 to 96.1 %, and seed 7 from 97.0 to 73.5 %, README)
    min_reveal: float | None = None
    #: the run ends when, for this many steps in a row, clusters are left but none is reachable
    #: and the map is not growing; default: 300 (2D, with ``min_reveal``), off (3D), see
    #: MODE_DEFAULTS; a number above the step budget (in TOML): off (at 50 steps, without
    #: ``min_reveal``, Intel seeds 0-4 all ended early, one at 38.4 %)
    unreachable_steps: int | None = None
    #: the run ends when, for this many steps in a row, clusters are left but none is
    #: reachable, the map is not growing and the robot stands where it stood (the tree's steps
    #: only turn it in place): a run never spends its budget standing still (the Intel map,
    #: seed 0, with ``ray_cast_viewpoints`` before its fallback: turning left and right in place
    #: from step 1690 to the budget's 3533); None (from Python) or a number above the step
    #: budget (in TOML): off
    standstill_steps: int | None = 100
    #: which cluster is the goal: "tour", the first of the shortest open tour through every
    #: cluster's viewpoints (after FUEL), or "nearest" by path length; default: "tour" (2D),
    #: "nearest" (3D), see MODE_DEFAULTS
    order: str | None = None
    #: a stall hands the global layer the motion until its visit ends (a try counted at a
    #: cluster: looked around at a viewpoint, or the drive to it stalled), instead of until the
    #: map grows again, which the global layer's own drive makes it do; default: see MODE_DEFAULTS
    hold_visit: bool | None = None
    #: a cluster's viewpoints are the known-free cells from which a ray cast through the map
    #: sees ``frontier_planner.min_cluster`` of its voxels (in range and vertical field of view,
    #: no surface on the way; FUEL's viewpoint test), not its sight footprint alone (where only
    #: cells the robot cannot reach see it, its reachable footprint cells), and a cluster that
    #: no known-free cell sees is given up on at once; default: see MODE_DEFAULTS
    ray_cast_viewpoints: bool | None = None
    #: once no cluster is reachable by its sight footprint, one whose footprint holds no cell
    #: the robot can reach is a goal from the reachable cells within the sensor's range that see
    #: it by that ray cast (FUEL's viewpoints over the range; tries from there counted apart);
    #: default: see MODE_DEFAULTS
    range_viewpoints: bool | None = None
    #: nats per metre: while the global layer drives towards a cluster, the tree plans anyway
    #: and each node's value gains this much per metre it stands nearer the cluster's
    #: viewpoints along the wavefront than the robot; the tree's step is taken where its best
    #: node is nearer (information on the way), else the drive's; 0: off (the drive alone)
    progress_weight: float = 0.0
    #: m: the cluster that the global layer's drive heads for stays its goal while no other
    #: cluster is nearer along the wavefront by more than this (arriving at another's
    #: viewpoint still counts there first); 0: the nearest at every replan; default: 0 (2D),
    #: 1.0 (3D), see MODE_DEFAULTS (with ``order = "nearest"`` only)
    commit_margin: float | None = None
    #: the look-around on arrival at a cluster's viewpoint turns left or right only as far as
    #: brings every frontier voxel of the part of the cluster it visits into the sensor's
    #: horizontal field of view at one of its headings (FUEL's viewpoint yaw), not a full turn
    #: in place (Yamauchi's sweep); default: see MODE_DEFAULTS
    turn_to_cluster: bool | None = None

    def __post_init__(self) -> None:
        if self.commit_margin is not None and not self.commit_margin >= 0:
            raise ConfigError(f"frontier.commit_margin must be >= 0, got {self.commit_margin!r}")
        if not self.progress_weight >= 0:
            raise ConfigError(f"frontier.progress_weight must be >= 0, got {self.progress_weight!r}")
        if self.stall_steps < 1:
            raise ConfigError(f"frontier.stall_steps must be >= 1, got {self.stall_steps}")
        if not self.stall_gain >= 0:
            raise ConfigError(f"frontier.stall_gain must be >= 0, got {self.stall_gain!r}")
        if self.min_reveal is not None and not self.min_reveal >= 0:
            raise ConfigError(f"frontier.min_reveal must be >= 0, got {self.min_reveal!r}")
        if self.unreachable_steps is not None and self.unreachable_steps < 1:
            raise ConfigError(f"frontier.unreachable_steps must be >= 1, got {self.unreachable_steps}")
        if self.standstill_steps is not None and self.standstill_steps < 1:
            raise ConfigError(f"frontier.standstill_steps must be >= 1, got {self.standstill_steps}")
        if self.order is not None and self.order not in FRONTIER_ORDERS:
            raise ConfigError(f"frontier.order must be one of {', '.join(FRONTIER_ORDERS)}, got {self.order!r}")


@dataclass
class PlannerConfig:
    """The planner: which one (``kind``), and the tree search settings (Algorithm 1)."""

    #: the planner (see volexplore.planners.PLANNERS): "mi_tree", the paper's information tree
    #: (Algorithm 1); "mi_greedy", the same information with horizon 1 (an ablation); "frontier",
    #: classic frontier exploration (Yamauchi 1997, ``[frontier_planner]``); "nbv", receding-horizon
    #: next-best-view exploration (Bircher et al. 2016, ``[nbv_planner]``).  The collision settings
    #: below (collision_samples, max_tilt_deg, prune_*, strict_clearance) apply to every planner.
    kind: str = "mi_tree"
    horizon: int = 3  #: T, the minimum planning horizon in primitives
    max_horizon: int = 12  #: the horizon extension stops here
    #: INFOMIN, nats: extend the horizon while the best value is at most this (and hand over to
    #: the global layer).  The paper gives no value; it should exceed what re-viewing mapped
    #: surfaces yields, which grows with the rays of the planning sensor; default: 200 (2D), 1 (3D)
    info_min: float | None = None
    sigma0: float = 1.0  #: pseudo-prior standard deviation of unseen voxels (Sec. V), m; the paper: 0.001
    branch_and_bound: bool = True  #: prune branches that cannot beat the best path (same result)
    #: the recursion after eq. (21): a view's predicted depths (eq. 13) weigh the voxels with the
    #: precisions its path's earlier views predict (eq. 14), not the map's alone
    path_recursion: bool = False
    prune_distance: float = 0.2  #: overlap pruning: position cell of a node, m
    prune_angle_deg: float = 30.0  #: overlap pruning: heading (and pitch) cell of a node, degrees
    collision_samples: int = 4  #: poses checked along each primitive
    max_tilt_deg: float = 45.0  #: 3D: largest angle between the body's z axis and the vertical
    max_nodes: int = 20000  #: the tree stops growing beyond this many nodes
    #: collision check keeps the radius between voxel centres too (the plain rule of Sec. VI can
    #: come about half a voxel closer); default: on in 3D, off in 2D (at 5 cm it closes narrow doors)
    strict_clearance: bool | None = None

    def __post_init__(self) -> None:
        if self.kind not in PLANNER_KINDS:
            raise ConfigError(f"planner.kind must be one of {', '.join(PLANNER_KINDS)}, got {self.kind!r}")
        if not 1 <= self.horizon <= self.max_horizon:
            raise ConfigError(f"planner: need 1 <= horizon <= max_horizon, got {self.horizon}, {self.max_horizon}")
        for name in ("sigma0", "prune_distance", "prune_angle_deg"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"planner.{name} must be > 0, got {getattr(self, name)!r}")
        if self.collision_samples < 1:
            raise ConfigError(f"planner.collision_samples must be >= 1, got {self.collision_samples}")


@dataclass
class FrontierPlannerConfig:
    """Frontier clusters with viewpoints: the ``frontier`` baseline, classic frontier
    exploration (Yamauchi 1997; see :class:`volexplore.frontier.FrontierPlanner`), and the
    global layer of the information planners (``[frontier]``)."""

    cell: float | None = None  #: wavefront cell size, m; default: 0.1 (2D), 0.2 (3D)
    min_cluster: int | None = None  #: frontier voxels a cluster needs to be a goal; default: 10 (2D), 100 (3D)
    reach: float = 0.5  #: known-free cells within this distance (per axis) of a cluster's voxels are its goal, m
    horizon: int = 3  #: depth of the primitive tree the robot drives by towards the goal
    max_tries: int = 3  #: a cluster is dropped after this many tries (arrived and looked around, or stuck)
    progress_steps: int = 8  #: a drive that gets no closer along the wavefront for this many steps is a try
    #: a drive that brings the robot back to a pose of two of its last this many drive replans
    #: cycles (a try); ROS map 2 seed 0 alternated between two goals with a period of 9
    cycle_replans: int = 32
    look_around: bool = True  #: a full turn in place on arrival at a cluster
    #: where no node of the drive's tree gets closer to the goal, a finer tree (half the
    #: overlap-pruning cells) a full turn deeper, of at most this many nodes, else turns in
    #: place, look for a way on, and the robot follows it
    #: (:meth:`volexplore.frontier.FrontierPlanner._escape`); 0: neither
    escape_nodes: int = 2000

    def __post_init__(self) -> None:
        if not self.escape_nodes >= 0:
            raise ConfigError(f"frontier_planner.escape_nodes must be >= 0, got {self.escape_nodes!r}")
        for name in ("cell", "reach"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise ConfigError(f"frontier_planner.{name} must be > 0, got {getattr(self, name)!r}")
        if self.min_cluster is not None and self.min_cluster < 1:
            raise ConfigError(f"frontier_planner.min_cluster must be >= 1, got {self.min_cluster!r}")
        for name in ("horizon", "max_tries", "progress_steps", "cycle_replans"):
            if getattr(self, name) < 1:
                raise ConfigError(f"frontier_planner.{name} must be >= 1, got {getattr(self, name)!r}")


@dataclass
class NBVPlannerConfig:
    """The ``nbv`` baseline: receding-horizon next-best-view exploration in the manner of
    NBVP (Bircher et al. 2016; see :class:`volexplore.nbv.NBVPlanner`)."""

    #: lambda, 1/m: a node's gain is discounted by exp(-lambda * path length from the root)
    degressive_coeff: float = 0.5
    initial_iterations: int = 30  #: random-tree nodes grown every replan (NBVP's N_init)
    cutoff_iterations: int = 200  #: while no node sees an unknown voxel, grow up to this many (N_TOL)
    max_samples: int = 2000  #: random samples drawn at most per replan (rejected ones included)
    #: gain lattice: count every gain_stride-th voxel per axis (times gain_stride^dim); default: 1 in
    #: the planar (2D) mode, 2 in 3D
    gain_stride: int | None = None
    keep_branch: bool = True  #: seed the next tree with the rest of the executed branch (receding horizon)

    def __post_init__(self) -> None:
        if not self.degressive_coeff >= 0:
            raise ConfigError(f"nbv_planner.degressive_coeff must be >= 0, got {self.degressive_coeff!r}")
        if not 1 <= self.initial_iterations <= self.cutoff_iterations:
            raise ConfigError(f"nbv_planner: need 1 <= initial_iterations <= cutoff_iterations, got "
                              f"{self.initial_iterations}, {self.cutoff_iterations}")
        if self.max_samples < self.cutoff_iterations:
            raise ConfigError(f"nbv_planner.max_samples must be >= cutoff_iterations, got {self.max_samples}")
        if self.gain_stride is not None and self.gain_stride < 1:
            raise ConfigError(f"nbv_planner.gain_stride must be >= 1, got {self.gain_stride!r}")


@dataclass
class Config:
    """A whole run's configuration."""

    seed: int = 0
    sensor: SensorConfig = field(default_factory=SensorConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    map: MapConfig = field(default_factory=MapConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    frontier: FrontierConfig = field(default_factory=FrontierConfig)
    frontier_planner: FrontierPlannerConfig = field(default_factory=FrontierPlannerConfig)
    nbv_planner: NBVPlannerConfig = field(default_factory=NBVPlannerConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def for_mode(self, planar: bool) -> "Config":
        """A copy with every key of :data:`MODE_DEFAULTS` left unset given its mode's value."""
        data = self.to_dict()
        for key in MODE_DEFAULTS:
            table, name = key.split(".")
            data[table][name] = mode_default(data[table][name], key, planar)
        return _convert(Config, data, "")


def _type_hints(cls: type) -> dict:
    return typing.get_type_hints(cls)


def _convert(cls: type, data: dict, where: str):
    """Build dataclass ``cls`` from ``data``, checking keys and value types."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'} must be a table, got {type(data).__name__}")
    hints = _type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"unknown key(s) in {where or 'config'}: {', '.join(unknown)} "
                          f"(valid: {', '.join(sorted(names))})")
    kwargs = {}
    for key, value in data.items():
        name = f"{where}.{key}" if where else key
        kwargs[key] = _coerce(hints[key], value, name)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where or 'config'}: {exc}") from exc


def _coerce(hint, value, name: str):
    if dataclasses.is_dataclass(hint):
        return _convert(hint, value, name)
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(types, "UnionType", None)):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} must be a list, got {value!r}")
        inner = args[0] if args else float
        return type(value)(_coerce(inner, v, f"{name}[{i}]") for i, v in enumerate(value)) \
            if origin is list else tuple(_coerce(inner, v, f"{name}[{i}]") for i, v in enumerate(value))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        return value
    return value


def config_from_dict(data: dict, base: Config | None = None) -> Config:
    """A :class:`Config` from nested dicts (TOML tables), over ``base``'s values."""
    merged = _merge(dataclasses.asdict(base or Config()), data)
    return _convert(Config, merged, "")


def _merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(path: str | Path, base: Config | None = None) -> Config:
    """Read a TOML configuration file (unknown keys are errors)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc
    try:
        return config_from_dict(data, base)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
