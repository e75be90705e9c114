"""Data-parallel scale-out over local devices with jax.sharding.

Worlds and minibatch samples are split over a 1-D mesh axis "data"; parameters are
replicated (or, with FSDP, the frozen base is stored sharded and gathered on use).
The rollout runs under shard_map so each device steps its own slice of worlds with
purely local code (the MJX-Warp kernels never see a partitioned array); the update
is ordinary jit over sharded arrays (GSPMD), which makes it the same computation for
any device count.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

AXIS = "data"


def is_multi_host_launch(environ=os.environ) -> bool:
    if environ.get("JAX_COORDINATOR_ADDRESS"):
        return True
    return any(int(environ.get(v, "1") or 1) > 1 for v in ("SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"))


def maybe_initialize_distributed() -> bool:
    """jax.distributed.initialize() (it reads the launcher's variables) on multi-host launches."""
    if not is_multi_host_launch():
        return False
    jax.distributed.initialize()
    return True


def make_mesh(num_devices: int = 0) -> Mesh:
    """1-D mesh over the first `num_devices` devices (0: all)."""
    devices = jax.devices()
    if isinstance(num_devices, bool) or not isinstance(num_devices, int) or not 0 <= num_devices <= len(devices):
        raise ValueError(
            f"mesh.devices={num_devices!r} is invalid: must be an int from 0 (all) to {len(devices)}, "
            f"the {len(devices)} {devices[0].platform} device(s) this process sees"
        )
    return Mesh(np.array(devices[: num_devices or len(devices)]), (AXIS,))


def check_divisible(num_worlds: int, mesh: Mesh):
    n = mesh.devices.size
    if num_worlds % n:
        below, above = num_worlds // n * n, (num_worlds // n + 1) * n
        nearest = f"{below} or {above}" if below else f"{above}"
        raise ValueError(
            f"num_worlds={num_worlds} is invalid: must be a multiple of the number of devices ({n}), "
            f"e.g. {nearest}; or set mesh.devices to a count that divides it"
        )


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P())


def batch_sharding(mesh: Mesh, axis: int = 0) -> NamedSharding:
    return NamedSharding(mesh, P(*([None] * axis), AXIS))


def replicate(tree, mesh: Mesh):
    return jax.device_put(tree, replicated(mesh))


def fsdp_shardings(tree, mesh: Mesh):
    """Per leaf: shard its largest axis that the mesh size divides; replicate the rest."""
    n = mesh.devices.size

    def spec(x):
        shape = getattr(x, "shape", ())
        axes = sorted(range(len(shape)), key=lambda a: -shape[a])
        for a in axes:
            if shape[a] % n == 0 and shape[a] >= n:
                return NamedSharding(mesh, P(*([None] * a), AXIS))
        return NamedSharding(mesh, P())

    return jax.tree.map(spec, tree)


def place_params(trainable, frozen, mesh: Mesh, fsdp: bool = False):
    trainable = replicate(trainable, mesh)
    frozen = jax.device_put(frozen, fsdp_shardings(frozen, mesh)) if fsdp else replicate(frozen, mesh)
    return trainable, frozen


def constrain_batch(mesh: Mesh):
    """with_sharding_constraint for per-sample arrays (leading axis over devices)."""
    sharding = batch_sharding(mesh)
    return lambda x: jax.lax.with_sharding_constraint(x, sharding)


def shard_worlds(fn, mesh: Mesh, in_specs, out_specs):
    """shard_map `fn` over the world axis; specs use AXIS for the world dimension."""
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)
