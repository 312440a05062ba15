"""Optional dependencies: an import that fails names the extra that installs it.

The core install (the Vessel, the CBF-QP, Mariner, the environments and wrappers)
needs only what it imports at module level; everything else is an extra of the
``pcbf-gym`` distribution (``pyproject.toml``):

- ``rl``: PyTorch, Stable-Baselines3, TensorBoard (:mod:`pcbf_gym.rl`, ``agents.sb3``);
- ``planning``: OMPL (:class:`pcbf_gym.planning.GlobalPlanner`);
- ``viz``: Matplotlib, imageio, MoviePy (the scripts' plots and GIFs, Gymnasium's
  ``RecordVideo``);
- ``locomotion``: PyTorch and MuJoCo Warp (training the legged Go2's policy);
- ``baselines``: CasADi, scikit-learn (the comparison's baseline A);
- ``rsl-rl``: rsl_rl and its TensorDict, plus ``rl`` (:mod:`pcbf_gym.rl.rsl_vec`,
  ``agents.rsl``, ``scripts/train_rsl.py``);
- ``deploy``: Cyclone DDS's Python binding (:mod:`pcbf_gym.deploy.node`, the
  ``pcbf-filter-node`` command), ONNX, onnxscript and onnxruntime (the policy export
  and stage) and rosbags (replay, recorder, and the node tests' CDR reference).

A module that needs one imports it inside ``try`` and raises :func:`missing_extra`'s
error on failure; a function that needs one late calls :func:`require_extra`.

Example:
    >>> try:
    ...     import nope
    ... except ImportError as err:
    ...     print(missing_extra(err, extra="rl", user="pcbf_gym.rl"))
    pcbf_gym.rl needs nope: pip install 'pcbf-gym[rl]' (No module named 'nope')
"""

from __future__ import annotations

import importlib
from types import ModuleType

from pcbf_gym.utils.checks import one_of, require

__all__ = ["EXTRAS", "missing_extra", "require_extra"]

#: The extras of the ``pcbf-gym`` distribution.
EXTRAS = (
    "rl",
    "planning",
    "viz",
    "locomotion",
    "baselines",
    "distributed",
    "docs",
    "rsl-rl",
    "deploy",
)

# Top-level import names as their projects call themselves.
_PROJECTS = {
    "torch": "PyTorch",
    "stable_baselines3": "Stable-Baselines3",
    "tensorboard": "TensorBoard",
    "ompl": "OMPL's Python bindings",
    "matplotlib": "Matplotlib",
    "imageio": "imageio",
    "moviepy": "MoviePy",
    "mujoco_warp": "MuJoCo Warp",
    "casadi": "CasADi",
    "sklearn": "scikit-learn",
    "ray": "Ray",
    "rsl_rl": "rsl_rl",
    "tensordict": "TensorDict",
    "onnx": "ONNX",
    "onnxscript": "onnxscript",
    "onnxruntime": "ONNX Runtime",
    "cyclonedds": "Cyclone DDS's Python binding",
    "rosbags": "rosbags",
}


def _check_extra(extra: str, user: str) -> None:
    one_of("extra", extra, EXTRAS)
    require(isinstance(user, str) and bool(user), "user", user, "a non-empty string")


def missing_extra(err: ImportError, *, extra: str, user: str) -> ImportError:
    """The error to raise when ``user`` cannot import an optional dependency.

    Args:
        err: The failed import's error; its ``name`` (the module not found) names the
            project in the message.
        extra: The ``pcbf-gym`` extra that installs the dependency (one of
            :data:`EXTRAS`).
        user: Who needs it, as the reader knows it (e.g. ``"pcbf_gym.rl"``).

    Returns:
        A ``ModuleNotFoundError`` (an ``ImportError``) reading ``"<user> needs
        <project>: pip install 'pcbf-gym[<extra>]' (<err>)"``; raise it ``from err``.
    """
    require(isinstance(err, ImportError), "err", err, "an ImportError")
    _check_extra(extra, user)
    name = (err.name or "").partition(".")[0]
    project = _PROJECTS.get(name, name or f"the {extra!r} extra")
    return ModuleNotFoundError(
        f"{user} needs {project}: pip install 'pcbf-gym[{extra}]' ({err})", name=err.name
    )


def require_extra(module: str, *, extra: str, user: str) -> ModuleType:
    """Import ``module`` (e.g. ``"ompl.base"``), or raise :func:`missing_extra`'s error.

    Raises:
        ModuleNotFoundError: If ``module`` cannot be imported; the message names the
            extra to install.
    """
    require(isinstance(module, str) and bool(module), "module", module, "a module name")
    _check_extra(extra, user)
    try:
        # the project first: a cached submodule would hide a package blocked since
        importlib.import_module(module.partition(".")[0])
        return importlib.import_module(module)
    except ImportError as err:
        raise missing_extra(err, extra=extra, user=user) from err
