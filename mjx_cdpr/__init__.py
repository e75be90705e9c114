"""mjx-cdpr environment: a cable-driven parallel robot in MJX, as a brax Env (docs/design.md, Contract 1)."""

from mjx_cdpr.config import OBJECT_NAMES, EnvConfig
from mjx_cdpr.tasks import INSTRUCTIONS, prompt

__all__ = ["EnvConfig", "CDPREnv", "BatchedEnv", "make_env", "INSTRUCTIONS", "OBJECT_NAMES", "prompt"]


def __getattr__(name):
    # The env pulls in MuJoCo/Warp; import it only when it is asked for.
    if name == "CDPREnv":
        from mjx_cdpr.env import CDPREnv

        return CDPREnv
    if name in ("BatchedEnv", "make_env"):
        from mjx_cdpr import batched

        return getattr(batched, name)
    raise AttributeError(f"module 'mjx_cdpr' has no attribute {name!r}")
