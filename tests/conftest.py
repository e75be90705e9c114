"""Session-wide test setup: CPU only, 4 forced host devices, persistent compile caches."""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "disable")
import jax  # noqa: E402

# One persistent compile cache for the whole run, shared by pytest-xdist's workers: a program that several tests
# (or both workers) build compiles once. `make test` gives each run a fresh folder (cold, as CI is).
jax.config.update(
    "jax_compilation_cache_dir", os.environ.get("MJX_CDPR_TEST_JAX_CACHE", os.path.expanduser("~/.cache/mjx_cdpr_jax"))
)
# Every program, the sub-second ones too: the workers and the processes the suite starts share thousands of small
# ones (measured, a fresh clone's make test: 693 s with a 0.5 s threshold, 652 s without).
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


# --- metrics.jsonl records of two runs that must agree (resume, kill/restart): everything but the timings ---
def untimed(record: dict) -> dict:
    from train.run.metrics import TIMING_KEYS

    return {k: v for k, v in record.items() if k not in TIMING_KEYS}


def assert_records_match(expected, got, *, rtol, atol):
    """The same keys per update, strings equal, numbers within tolerance (timings dropped first)."""
    import numpy as np

    for want, have in zip(map(untimed, expected), map(untimed, got), strict=True):
        assert want.keys() == have.keys()
        for key in want:
            if isinstance(want[key], str):
                assert have[key] == want[key]
            else:
                message = f"update {want['update']} {key}"
                np.testing.assert_allclose(have[key], want[key], rtol=rtol, atol=atol, err_msg=message)


# --- a bad input: one line, exit status 1, nothing in the user's folders changed (test_*inputs*.py) ---
def folder_tree(folder) -> dict:
    """Every path under `folder` (folders too) with the bytes of the files."""
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None for p in sorted(folder.rglob("*"))}


def assert_refused(main, argv, root, *needles) -> str:
    """main(argv) exits with one error line holding every needle and leaves `root` as it was."""
    import pytest

    before = folder_tree(root)
    with pytest.raises(SystemExit) as stop:
        main(argv)
    message = stop.value.code
    assert isinstance(message, str), f"exit status {message!r}: expected 1, with the error as its message"
    assert "\n" not in message.strip() and "error: " in message, message
    for needle in needles:
        assert needle in message, (needle, message)
    assert folder_tree(root) == before  # nothing written, moved or deleted
    return message


import pytest  # noqa: E402

# --- pytest-xdist's order (`make test`: --dist loadfile --no-loadscope-reorder) ---
# Each file runs on one worker (its module fixtures, and tests/test_train_e2e.py's shared PPO run, are built once).
# Files go out longest first (their durations in `make test --durations`), each worker taking the next as it runs
# dry, so that the two finish together; the files not named follow in their usual order.
LONGEST_FILES_FIRST = (
    "test_train_e2e.py",
    "test_soak.py",  # no MJX-Warp: the other worker compiles Warp's kernels meanwhile, once, not both at the start
    "test_train_runs.py",
    "test_env.py",
    "test_brax.py",
    "test_swap_control.py",
    "test_reliability.py",
    "test_aux_warmup.py",
    "test_policy_lora.py",
    "test_policy_heads.py",
    "test_physics.py",
    "test_validator.py",
    "test_controller.py",
    "test_export.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: a file's tests keep their order


# --- mjx_cdpr env fixtures (test_env.py, test_rendering.py): built and compiled once per session ---

ENV_TEST_WORLDS = 4


class CompiledEnv:
    """A BatchedEnv (what the trainer, the validator and the benchmark use), its per-world CDPREnv and
    their jitted functions."""

    def __init__(self, config, num_worlds):
        from mjx_cdpr.batched import BatchedEnv

        self.batched = BatchedEnv(config, num_worlds)
        self.env = env = self.batched.base
        self.reset = jax.jit(self.batched.reset)
        self.reset_with = jax.jit(self.batched.reset_with)
        self.step = jax.jit(self.batched.step)
        self.reset_to = jax.jit(jax.vmap(env.reset_to))

    def keys(self, seed, n=ENV_TEST_WORLDS):
        return jax.random.split(jax.random.PRNGKey(seed), n)


@pytest.fixture(scope="session")
def warp_env():
    """impl="warp", 48 px rendering of both cameras, all 12 instructions, 3-decision episodes."""
    from mjx_cdpr import EnvConfig

    cfg = EnvConfig(impl="warp", render=True, camera_size=48, instructions="all", episode_decisions=3)
    return CompiledEnv(cfg, ENV_TEST_WORLDS)


# ---------------------------------------------------------------------------------------------
# Trainer fixtures (train/, tests/test_train_*.py): one tiny PPO run shared by every trainer test.
# ---------------------------------------------------------------------------------------------
TRAIN_TEST_POLICY = {"llm": {"layers": 1}, "dino": {"depth": 2}, "siglip": {"depth": 2}}


def _train_env_factory():
    """The real CDPREnv (None), or with MJX_CDPR_TRAIN_TEST_ENV=pointmass a tiny pure-JAX stand-in for
    debugging the trainer's algorithms quickly."""
    if os.environ.get("MJX_CDPR_TRAIN_TEST_ENV") == "pointmass":
        from train_pointmass import PointMassEnv

        return PointMassEnv
    return None


TRAIN_ENV_FACTORY = _train_env_factory()


def train_test_config(out_dir, **sections):
    """A tiny real-env / tiny-policy TrainConfig (impl="warp" as every shipped recipe, render=False, one device);
    `sections` override keys."""
    from train.run.config import TrainConfig, _merge

    tree = {
        "stage": "ppo",
        "seed": 0,
        "num_updates": 4,
        "num_worlds": 8,
        "decisions_per_update": 4,
        "out_dir": str(out_dir),
        "env": {
            "impl": "warp",
            "render": False,
            "instructions": "directions",
            "domain_randomization": False,
        },
        # One device: MJX-Warp launches its kernels once per device, so on the forced CPU devices every step of a
        # 4-device run costs four launches of each (8 s an update instead of 2). The tests of sharding name theirs.
        "mesh": {"devices": 1},
        "policy": {"name": "tiny", "seed": 0, "overrides": TRAIN_TEST_POLICY},
        "ppo": {"lr": 3e-5, "epochs": 2, "minibatches": 2},
        "grpo": {"lr": 3e-5, "epochs": 1, "minibatches": 2, "group_size": 2},
        "checkpoint": {"every": 1, "keep": 2},
        "eval": {
            "every": 0,
            "episodes_per_instruction": 2,
            "test_directions": 2,
            "test_per_object": 1,
            "batch_size": 16,
            "baselines": False,  # the stay-put / random columns compile a second runner (tests/test_validator.py)
        },
        "log": {"tensorboard": True, "progress": False},
    }
    return TrainConfig.from_dict(_merge(tree, sections))


@pytest.fixture(scope="session")
def ppo_run(tmp_path_factory):
    """4 PPO updates on 8 worlds (one device), checkpoint every update, then the test table. 60-90 s (2-core CPU):
    the real env's update program and the test table's, compiled once for every test of tests/test_train_e2e.py."""
    from train.run.loop import fit

    cfg = train_test_config(tmp_path_factory.mktemp("ppo_run") / "run")
    result = fit(cfg, resume=False, quiet=True, base_env_factory=TRAIN_ENV_FACTORY)
    result["cfg"] = cfg
    return result


# ---------------------------------------------------------------------------------------------
# CDPR model / controller fixtures (tests/test_physics.py, test_controller.py, test_actions.py).
# One jitted, vmapped rollout program per (impl, worlds, sub-actions): every test that steps MJX
# shares it, so each impl compiles once per session.
# ---------------------------------------------------------------------------------------------
CDPR_SUBSTEPS = 5  # physics substeps per 0.05 s sub-action at the default 0.01 s timestep
CDPR_WARP_CONTACTS = 48  # per world
CDPR_WARP_CONSTRAINTS = 256  # per world


class CDPRRollout:
    """Batched closed-loop (or open-loop replay) rollouts of the robot under the cable-space PID.

    ``run(ee_pos (n, 3), targets (n, T, 3), ...)`` resets ``n`` worlds with ``robot.reset_qpos`` and
    holds each sub-action target for ``CDPR_SUBSTEPS`` physics steps, the controller running every
    step; ``ctrl`` (n, T, substeps, nu) with ``open_loop`` (n,) replays given controls instead.
    Returns numpy traces per physics step: ``ee`` (n, K, 3), ``ten`` (n, K, 4), ``qpos`` (n, K, nq),
    ``ctrl`` (n, K, nu), ``ref`` (n, K, 3) with K = T * substeps, and ``t`` (K,) the time after each step.
    With ``use_hold`` each sub-action is one ``controller.hold`` call instead (no open-loop replay;
    traces hold the state after each sub-action, K = T, ``ctrl``/``ref`` omitted).
    """

    def __init__(self, model, index, impl, n_worlds, n_subactions, params=None, use_hold=False):
        import warnings

        import jax.numpy as jnp
        from mujoco import mjx

        from mjx_cdpr import controller, robot
        from mjx_cdpr.rendering import quiet_warp

        quiet_warp()
        self.model, self.index, self.impl = model, index, impl
        self.n_worlds, self.n_subactions, self.use_hold = n_worlds, n_subactions, use_hold
        self.params = params or controller.DEFAULT_PARAMS
        self.mx = mjx.put_model(model, impl=impl)
        kw = {"naconmax": n_worlds * CDPR_WARP_CONTACTS, "njmax": CDPR_WARP_CONSTRAINTS} if impl == "warp" else {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            d0 = mjx.make_data(model, impl=impl, **kw)
        limit = jnp.asarray(index.cable_max_length, jnp.float32)
        params, mx = self.params, self.mx

        def reset(ee_pos, yaw, object_pos):
            qpos, ctrl = robot.reset_qpos(index, ee_pos, yaw, object_pos)
            # reset_qpos puts every tendon exactly at its limit; the first mjx.step recomputes the rest
            d = d0.replace(qpos=qpos, ctrl=ctrl, ten_length=limit)
            return d, controller.init_controller_state(params, index, ee_pos, ee_yaw=yaw)

        def run_hold(d, s, tpos, tyaw, tgrip, ctrl_seq, open_loop):
            del ctrl_seq, open_loop

            def sub_action(carry, x):
                tp, ty, tg = x
                d, s = controller.hold(mx, *carry, tp, ty, tg, CDPR_SUBSTEPS, params, index)
                out = {"ee": d.xpos[index.ee_body_id], "ten": d.ten_length[index.tendon_ids], "qpos": d.qpos}
                return (d, s), out

            return jax.lax.scan(sub_action, (d, s), (tpos, tyaw, tgrip))[1]

        def run(d, s, tpos, tyaw, tgrip, ctrl_seq, open_loop):
            def sub_action(carry, x):
                tp, ty, tg, cs = x

                def physics_step(carry, c_given):
                    d, s = carry
                    ctrl, s = controller.control(params, index, s, d, tp, ty, tg)
                    ctrl = jnp.where(open_loop, c_given, ctrl)
                    d = mjx.step(mx, d.replace(ctrl=ctrl))
                    out = {
                        "ee": d.xpos[index.ee_body_id],
                        "ten": d.ten_length[index.tendon_ids],
                        "qpos": d.qpos,
                        "ctrl": ctrl,
                        "ref": s.ref_pos,
                    }
                    return (d, s), out

                return jax.lax.scan(physics_step, carry, cs)

            (d, s), trace = jax.lax.scan(sub_action, (d, s), (tpos, tyaw, tgrip, ctrl_seq))
            return trace

        self._reset = jax.jit(jax.vmap(reset))
        self._run = jax.jit(jax.vmap(run_hold if use_hold else run))

    def run(self, ee_pos, targets, yaw=None, gripper=None, object_pos=None, start_yaw=None, ctrl=None, open_loop=None):
        import numpy as np

        idx, T, S = self.index, self.n_subactions, CDPR_SUBSTEPS
        ee_pos = np.asarray(ee_pos, np.float32)
        n = len(ee_pos)
        if n > self.n_worlds:
            raise ValueError(f"{n} worlds requested, the program has {self.n_worlds}")
        targets = np.asarray(targets, np.float32)
        assert targets.shape == (n, T, 3), targets.shape
        yaw = np.zeros((n, T), np.float32) if yaw is None else np.asarray(yaw, np.float32)
        gripper = np.zeros((n, T), np.float32) if gripper is None else np.asarray(gripper, np.float32)
        if object_pos is None:
            object_pos = np.broadcast_to(idx.park_positions, (n,) + idx.park_positions.shape)
        start_yaw = np.zeros(n, np.float32) if start_yaw is None else np.asarray(start_yaw, np.float32)
        if self.use_hold and (ctrl is not None or open_loop is not None):
            raise ValueError("open-loop replay needs use_hold=False")
        ctrl = np.zeros((n, T, S, idx.nu), np.float32) if ctrl is None else np.asarray(ctrl, np.float32)
        open_loop = np.zeros(n, bool) if open_loop is None else np.asarray(open_loop, bool)

        def pad(x):  # fill unused worlds with copies of world 0
            x = np.asarray(x)
            return np.concatenate([x, np.repeat(x[:1], self.n_worlds - n, 0)]) if n < self.n_worlds else x

        d, s = self._reset(pad(ee_pos), pad(start_yaw), pad(np.asarray(object_pos, np.float32)))
        trace = self._run(d, s, pad(targets), pad(yaw), pad(gripper), pad(ctrl), pad(open_loop))
        steps = 1 if self.use_hold else S
        out = {
            k: np.asarray(v)[:n].reshape((n, T * steps) + v.shape[2 + (not self.use_hold) :]) for k, v in trace.items()
        }
        out["t"] = (np.arange(T * steps) + 1) * idx.timestep * (S // steps)
        return out


@pytest.fixture(scope="session")
def cdpr_model():
    """(mujoco.MjModel, robot.ModelIndex) of the default model (all eight objects, parked)."""
    from mjx_cdpr import robot

    return robot.build_model()


_CDPR_ROLLOUTS = {}


@pytest.fixture(scope="session")
def cdpr_rollout(cdpr_model):
    """cdpr_rollout(impl, n_worlds, n_subactions, use_hold=False) -> a CDPRRollout, one per session per key."""

    def get(impl, n_worlds, n_subactions, use_hold=False):
        key = (impl, n_worlds, n_subactions, use_hold)
        if key not in _CDPR_ROLLOUTS:
            _CDPR_ROLLOUTS[key] = CDPRRollout(*cdpr_model, impl, n_worlds, n_subactions, use_hold=use_hold)
        return _CDPR_ROLLOUTS[key]

    return get
