"""Environment configuration and the task's shared facts: every tunable of the CDPR tasks, with the spec's
defaults, and the constants every layer (env, policy, trainer) imports from here.

API:
    EnvConfig(...)            frozen dataclass; construct with keyword overrides. camera_size: both cameras'
                              resolution (px, square); reward: the reward's weights, a mjx_cdpr.rewards.RewardConfig.
    EnvConfig.validate()      raises ValueError naming the bad field and its allowed range.
    EnvConfig.replace(**kw)   validated copy with some fields changed.
    EnvConfig.stream_of(split)  the scene seed stream of "train", "val" or "test" (disjoint).
    substeps(ctrl_dt, timestep)  physics steps per control tick; ValueError unless an integer ratio.
    PHYSICS_FIELDS            the EnvConfig fields robot.build_model reads; validate_physics(**them) checks them.
    OBJECT_NAMES              the object categories, in model order (defined in mjx_cdpr/instructions.py).
    ACTION_DIM                5 = (dx, dy, dz, dyaw, gripper) per sub-action.
    PROPRIO_DIM               5 = (x, y, z, yaw, gripper opening) of the end-effector.
    CAMERAS                   ("overview", "wrist"): the rendered cameras, in observation order.
    image_key(camera), IMAGE_KEYS   observation keys of the camera images: "pixels/<camera>".
    WORKSPACE_XY_LIMIT, WORKSPACE_Z_MAX   the workspace box: |x|, |y| <= 0.45 m, z <= 0.60 m.
    DEFAULT_TIMESTEP, DEFAULT_INTEGRATOR, INTEGRATORS   0.01 s, "implicitfast", the MuJoCo integrators by name.
    SPLITS                    ("train", "val", "test").
    OBJECT_SETS               the objects' asset sets by name (EnvConfig.objects): "scans" (YCB scans, the
                              default) and "proxies" (the hand-made lathe meshes), each a folder under assets/.
    VIEWS, CameraView         the camera layouts by name: "paper" (the spec's overview and wrist cameras) and
                              "workspace" (a top-down overview framing the table, a wide-angle wrist camera).
    CRITIC_OBS_DIM            6 = target - tool (3) and tool position (3): obs["critic"], training-time only.
"""

from __future__ import annotations

import dataclasses
import math

from mjx_cdpr.instructions import OBJECT_NAMES  # noqa: F401 (the task's facts are imported from here too)
from mjx_cdpr.rewards import RewardConfig

ACTION_DIM = 5
PROPRIO_DIM = 5
CAMERAS: tuple[str, ...] = ("overview", "wrist")
WORKSPACE_XY_LIMIT = 0.45  # m, |x| and |y| of the end-effector target and the scene
WORKSPACE_Z_MAX = 0.60  # m, highest end-effector target
DEFAULT_TIMESTEP = 0.01  # s: 5 physics substeps per 0.05 s control tick
DEFAULT_INTEGRATOR = "implicitfast"
INTEGRATORS = ("euler", "implicitfast", "implicit", "rk4")
PHYSICS_FIELDS = ("timestep", "integrator", "solver_iterations", "ls_iterations", "object_collisions")
TARGET_OFFSET_DIM = 3  # privileged_obs: target - tool position, appended to proprio
CRITIC_OBS_DIM = 6  # obs["critic"]: target - tool, tool position (an asymmetric critic / auxiliary target)
SPLITS = ("train", "val", "test")
IMPLS = ("warp", "jax")
# The object asset sets robot.build_model can load, by name: the folder (under assets/) of their MJCF files.
# "scans": YCB scans (assets/objects/make_scans.py); "proxies": the hand-made lathe meshes (make_meshes.py there).
OBJECT_SETS = {"scans": "objects", "proxies": "objects/proxies"}
INSTRUCTION_SETS = ("directions", "all")
# episode_decisions at most: 1000 decisions of 0.05 s x chunk 8 is 400 s of robot time; an episode of millions never
# ends its evaluation.
MAX_EPISODE_DECISIONS = 1000


@dataclasses.dataclass(frozen=True)
class CameraView:
    """One camera's placement: position (m) and orientation (w, x, y, z) in its parent frame, vertical fov."""

    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    fovy: float


# "paper": the spec's cameras as assets/cdpr.xml places them (overview = the reference free camera, look-at
# (0, 0, 0.10), distance 1.5 m, elevation -30 deg; wrist fovy 60, 0.05 m off-axis, 0.07 m up, looking down).
# "workspace": the overview straight down from 1.25 m with the table's object area (|x|, |y| <= 0.45 m at
# the table top) across the image, and the wrist camera at the paper's mount with a 110 deg field of view,
# so that objects up to about 0.3 m from the tool are in view (60 deg: 0.14 m).
VIEWS: dict[str, dict[str, CameraView] | None] = {
    "paper": None,
    "workspace": {
        "overview": CameraView(pos=(0.0, 0.0, 1.25), quat=(1.0, 0.0, 0.0, 0.0), fovy=46.0),
        "wrist": CameraView(pos=(0.05, 0.0, 0.07), quat=(1.0, 0.0, 0.0, 0.0), fovy=110.0),
    },
}


def image_key(camera: str) -> str:
    """The observation key of a camera's image."""
    return f"pixels/{camera}"


IMAGE_KEYS: tuple[str, ...] = tuple(image_key(camera) for camera in CAMERAS)


def substeps(ctrl_dt: float, timestep: float) -> int:
    """Physics substeps per control tick; raises if ``ctrl_dt`` is not an integer multiple of ``timestep``."""
    n = int(round(ctrl_dt / timestep))
    if n < 1 or abs(n * timestep - ctrl_dt) > 1e-9:
        raise ValueError(f"ctrl_dt={ctrl_dt} is not an integer multiple of timestep={timestep}")
    return n


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check(owner: str, name: str, value, ok: bool, allowed: str) -> None:
    if not ok:
        raise ValueError(f"{owner}.{name}={value!r} is invalid: must be {allowed}")


def validate_physics(
    timestep, integrator, solver_iterations, ls_iterations, object_collisions, owner: str = "EnvConfig"
) -> None:
    """The checks of the PHYSICS_FIELDS (EnvConfig.validate and robot.build_model's keywords)."""
    finite = isinstance(timestep, (int, float)) and math.isfinite(timestep)
    _check(owner, "timestep", timestep, finite and timestep > 0, "a finite number > 0")
    _check(owner, "integrator", integrator, integrator in INTEGRATORS, f"one of {INTEGRATORS}")
    for name, value in (("solver_iterations", solver_iterations), ("ls_iterations", ls_iterations)):
        count = isinstance(value, int) and not isinstance(value, bool) and value >= 1
        _check(owner, name, value, value is None or count, "None or an int >= 1")
    _check(owner, "object_collisions", object_collisions, isinstance(object_collisions, bool), "a bool")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    # Simulation backend. The batch renderer needs Warp data, so render=True requires impl="warp".
    impl: str = "warp"
    render: bool = True
    camera_size: int = 224  # camera resolution (px, square); the policy's towers take it as it is
    views: str = "paper"  # camera layout, a key of VIEWS
    objects: str = "scans"  # the objects' asset set, a key of OBJECT_SETS ("proxies": the hand-made meshes)
    # MJX-Warp preallocates contact/constraint buffers (measured here: 13-41 constraint rows per world).
    warp_contacts_per_world: int = 48
    warp_constraints_per_world: int = 256
    # Physics (mjx_cdpr.robot.build_model). None: MuJoCo's own solver iteration counts.
    timestep: float = DEFAULT_TIMESTEP
    integrator: str = DEFAULT_INTEGRATOR
    solver_iterations: int | None = None
    ls_iterations: int | None = None
    object_collisions: bool = True  # False: objects touch the table, the floor and the gripper, not each other
    # Decision / control timing.
    chunk: int = 8
    ctrl_dt: float = 0.05
    episode_decisions: int = 4
    # False (the paper's): the first sub-action within the success radius ends the episode and earns the success
    # bonus once. True (ours): the episode runs to its limit and every sub-action within the radius earns the bonus,
    # so staying at the target pays and leaving it costs (training then sees the states after first passage).
    hold: bool = False
    instructions: str = "directions"
    # Training scenes' instruction: < 0 uniform over the directions and the present objects' "move to" (the
    # paper's); in [0, 1] the probability of a "move to <object>" (instructions="all"). Evaluation is unaffected.
    object_share: float = -1.0
    # Scene sampling (spec section 5).
    min_objects: int = 2
    max_objects: int = 3
    object_xy_bound: float = 0.30
    min_object_gap: float = 0.03
    min_ee_distance: float = 0.12
    ee_start_xy_bound: float = 0.18
    ee_start_z: float = 0.40
    scene_candidates: int = 64
    # Tasks and success (spec section 6).
    direction_goal_distance: float = 0.25
    direction_success_distance: float = 0.20
    object_success_radius: float = 0.05
    object_success_radius_tight: float = 0.02
    # Reward r_t = w_p (d_{t-1} - d_t) + b_s 1[success] - w_a P(a) + w_prox / (1 + (d/s)^2): its weights.
    reward: RewardConfig = RewardConfig()
    # Domain randomisation, per world, resampled every episode.
    domain_randomization: bool = True
    color_jitter: float = 0.08
    light_intensity_range: tuple[float, float] = (0.7, 1.3)
    light_direction_noise: float = 0.15
    camera_position_noise: float = 0.01
    camera_rotation_noise: float = 0.02
    # Debugging only, never for reported results: proprio also holds the target's offset from the tool.
    privileged_obs: bool = False
    # Disjoint seed streams for scenes (jax.random.fold_in ids): training, validation (checkpoint
    # selection, the training-time eval) and test (the final table only).
    train_stream: int = 0
    test_stream: int = 1
    val_stream: int = 2

    def __post_init__(self):
        self.validate()

    def replace(self, **changes) -> EnvConfig:
        return dataclasses.replace(self, **changes)

    @property
    def action_size(self) -> int:
        return self.chunk * ACTION_DIM

    @property
    def proprio_size(self) -> int:
        return PROPRIO_DIM + (TARGET_OFFSET_DIM if self.privileged_obs else 0)

    def stream_of(self, split: str) -> int:
        if split not in SPLITS:
            raise ValueError(f"split={split!r} must be one of {SPLITS}")
        return {"train": self.train_stream, "val": self.val_stream, "test": self.test_stream}[split]

    def validate(self) -> EnvConfig:
        def check(name: str, ok: bool, allowed: str):
            _check("EnvConfig", name, getattr(self, name), ok, allowed)

        def positive(name: str):
            value = getattr(self, name)
            check(name, isinstance(value, (int, float)) and math.isfinite(value) and value > 0, "a finite number > 0")

        def non_negative(name: str):
            value = getattr(self, name)
            check(name, isinstance(value, (int, float)) and math.isfinite(value) and value >= 0, "a finite number >= 0")

        for field in dataclasses.fields(self):  # kinds first: the range checks below compare numbers
            value, default = getattr(self, field.name), field.default
            if isinstance(default, bool):
                check(field.name, isinstance(value, bool), "a bool")
            elif isinstance(default, int):  # true is an int to Python; the range checks below catch the rest
                check(field.name, not isinstance(value, bool), "an int")
            elif isinstance(default, float):
                check(field.name, _is_number(value), "a finite number")
            elif isinstance(default, tuple):
                pair = isinstance(value, (tuple, list)) and len(value) == len(default)
                check(field.name, pair and all(map(_is_number, value)), f"a pair of numbers like {default}")
        check("impl", self.impl in IMPLS, f"one of {IMPLS}")
        check("render", isinstance(self.render, bool), "a bool")
        check(
            "render",
            not (self.render and self.impl != "warp"),
            "False when impl='jax' (the MJX batch renderer needs Warp data: use impl='warp' to render)",
        )
        check("camera_size", isinstance(self.camera_size, int) and 8 <= self.camera_size <= 1024, "an int in [8, 1024]")
        check("views", isinstance(self.views, str) and self.views in VIEWS, f"one of {tuple(VIEWS)}")
        check("objects", isinstance(self.objects, str) and self.objects in OBJECT_SETS, f"one of {tuple(OBJECT_SETS)}")
        check(
            "warp_contacts_per_world",
            isinstance(self.warp_contacts_per_world, int) and 1 <= self.warp_contacts_per_world <= 4096,
            "an int in [1, 4096]",
        )
        check(
            "warp_constraints_per_world",
            isinstance(self.warp_constraints_per_world, int) and 1 <= self.warp_constraints_per_world <= 65536,
            "an int in [1, 65536]",
        )
        validate_physics(**{name: getattr(self, name) for name in PHYSICS_FIELDS})
        check("chunk", isinstance(self.chunk, int) and 1 <= self.chunk <= 64, "an int in [1, 64]")
        positive("ctrl_dt")
        try:
            substeps(self.ctrl_dt, self.timestep)
        except ValueError:
            check("ctrl_dt", False, f"an integer multiple of timestep={self.timestep}")
        check(
            "episode_decisions",
            isinstance(self.episode_decisions, int) and 1 <= self.episode_decisions <= MAX_EPISODE_DECISIONS,
            f"an int in [1, {MAX_EPISODE_DECISIONS}]",
        )
        check("instructions", self.instructions in INSTRUCTION_SETS, f"one of {INSTRUCTION_SETS}")
        share = self.object_share
        check(
            "object_share",
            isinstance(share, (int, float)) and not isinstance(share, bool) and math.isfinite(share) and share <= 1,
            "a number in [0, 1], or < 0 for uniform over the valid instructions",
        )
        check(
            "object_share",
            share <= 0 or self.instructions == "all",
            "<= 0 when instructions='directions' (no object instructions to draw)",
        )
        check(
            "min_objects",
            isinstance(self.min_objects, int) and 1 <= self.min_objects <= len(OBJECT_NAMES),
            f"an int in [1, {len(OBJECT_NAMES)}]",
        )
        check(
            "max_objects",
            isinstance(self.max_objects, int) and self.min_objects <= self.max_objects <= len(OBJECT_NAMES),
            f"an int in [min_objects={self.min_objects}, {len(OBJECT_NAMES)}]",
        )
        xy, z_max = WORKSPACE_XY_LIMIT, WORKSPACE_Z_MAX
        check("object_xy_bound", 0 < self.object_xy_bound <= xy, f"in (0, {xy}] m (the workspace box)")
        non_negative("min_object_gap")
        non_negative("min_ee_distance")
        check("ee_start_xy_bound", 0 <= self.ee_start_xy_bound <= xy, f"in [0, {xy}] m (the workspace box)")
        check("ee_start_z", 0.2 <= self.ee_start_z <= z_max, f"in [0.2, {z_max}] m (the workspace box)")
        check("scene_candidates", isinstance(self.scene_candidates, int) and self.scene_candidates >= 1, "an int >= 1")
        positive("direction_goal_distance")
        check(
            "direction_success_distance",
            0 < self.direction_success_distance <= self.direction_goal_distance,
            f"in (0, direction_goal_distance={self.direction_goal_distance}]",
        )
        positive("object_success_radius")
        check(
            "object_success_radius_tight",
            0 < self.object_success_radius_tight <= self.object_success_radius,
            f"in (0, object_success_radius={self.object_success_radius}]",
        )
        check("reward", isinstance(self.reward, RewardConfig), "a RewardConfig (mjx_cdpr.rewards)")
        check("domain_randomization", isinstance(self.domain_randomization, bool), "a bool")
        check("color_jitter", 0 <= self.color_jitter <= 0.5, "in [0, 0.5]")
        lo, hi = self.light_intensity_range
        check("light_intensity_range", 0 < lo <= hi <= 3, "(lo, hi) with 0 < lo <= hi <= 3")
        check("light_direction_noise", 0 <= self.light_direction_noise <= 0.5, "in [0, 0.5] (unit-vector noise)")
        check("camera_position_noise", 0 <= self.camera_position_noise <= 0.05, "in [0, 0.05] m")
        check("camera_rotation_noise", 0 <= self.camera_rotation_noise <= 0.1, "in [0, 0.1] rad")
        check("privileged_obs", isinstance(self.privileged_obs, bool), "a bool")
        streams = (self.train_stream, self.val_stream, self.test_stream)
        for name in ("train_stream", "val_stream", "test_stream"):
            check(name, isinstance(getattr(self, name), int), "an int")
        check("test_stream", len(set(streams)) == 3, f"distinct from train_stream and val_stream {streams[:2]}")
        return self
