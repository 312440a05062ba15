"""The simulators under :class:`~pcbf_gym.locomotion.batched.BatchedLocomotion`.

Both step ``n`` copies of the legged Go2 (:func:`~pcbf_gym.locomotion.env.locomotion_model`)
and expose the same torch tensors, written in place, so that the task code does not
know which one runs:

* :class:`WarpPhysics`: MuJoCo Warp, one batched model on a CUDA device (or, slowly,
  the CPU); the tensors are views of the simulator's arrays (no copies).
* :class:`RolloutPhysics`: MuJoCo's C ``rollout`` over ``threads`` CPU threads, one
  ``MjModel`` copy per world (so that each world keeps its randomised parameters). It
  needs no GPU and is ~10x faster on a CPU than MuJoCo Warp there; the trunk pose, the
  foot positions and the actuator forces come back as sensors. The solver's warm start
  is not carried across control steps (``rollout`` does not return it).

Tensors (``n`` worlds): ``qpos (n, nq)``, ``qvel (n, nv)``, ``ctrl (n, nu)``, ``warm (n,
nv)`` (solver warm start, zeroed at resets), ``friction (n, ngeom, 3)``, ``mass (n,
nbody)``, ``gain``/``bias (n, nu, 10)`` (actuator parameters); after :meth:`step`,
:meth:`trunk_rot` ``(n, 3, 3)`` (B -> world), :meth:`foot_z` ``(n, 4)`` (m) and
:meth:`force` ``(n, nu)`` (N m) describe the state at the start of the last physics
step, as MuJoCo's ``xmat``/``geom_xpos``/``actuator_force`` after ``mj_step`` do.
"""

from __future__ import annotations

import copy
from typing import Any

import mujoco
import numpy as np

from pcbf_gym.robots import go2_constants as C
from pcbf_gym.utils.frames import quat_to_mat
from pcbf_gym.utils.optional import missing_extra, require_extra

try:
    import torch
except ImportError as err:
    raise missing_extra(err, extra="locomotion", user=__name__) from err

__all__ = ["PHYSICS", "RolloutPhysics", "WarpPhysics"]

#: Simulator names accepted by ``BatchedLocomotion(physics=...)``.
PHYSICS = ("warp", "rollout")
#: Model fields randomised per world.
_BATCHED = ("geom_friction", "body_mass", "actuator_gainprm", "actuator_biasprm")


def _initial_data(mjm: mujoco.MjModel) -> mujoco.MjData:
    mjd = mujoco.MjData(mjm)
    mujoco.mj_resetDataKeyframe(mjm, mjd, 0)
    mujoco.mj_forward(mjm, mjd)
    return mjd


class WarpPhysics:
    """MuJoCo Warp on ``device``; ``graph`` replays the substeps as a CUDA graph."""

    def __init__(
        self, mjm: mujoco.MjModel, n: int, substeps: int, device: str, graph: bool
    ) -> None:
        import warp as wp

        from pcbf_gym.utils.warp_init import init_warp

        mjw = require_extra("mujoco_warp", extra="locomotion", user="WarpPhysics")
        init_warp()

        self._wp, self._mjw, self.substeps, self.device = wp, mjw, substeps, device
        with wp.ScopedDevice(device):
            self.m = mjw.put_model(mjm, batch_sizes=dict.fromkeys(_BATCHED, n))
            self.d = mjw.put_data(mjm, _initial_data(mjm), nworld=n, nconmax=8, njmax=64)
        t = wp.to_torch
        self.tdev = t(self.d.qpos).device
        self.qpos, self.qvel, self.ctrl = t(self.d.qpos), t(self.d.qvel), t(self.d.ctrl)
        self.warm = t(self.d.qacc_warmstart)
        self.friction, self.mass = t(self.m.geom_friction), t(self.m.body_mass)
        self.gain, self.bias = t(self.m.actuator_gainprm), t(self.m.actuator_biasprm)
        # MuJoCo Warp 4.2 keeps body orientations as quaternions only (no Data.xmat)
        self._xmat = t(self.d.xmat) if hasattr(self.d, "xmat") else None
        self._xquat = t(self.d.xquat)
        self._geom_xpos = t(self.d.geom_xpos)
        self._force = t(self.d.actuator_force)
        self._trunk = mjm.body("go2").id
        self._feet = [mjm.geom(f"go2_{leg}_foot").id for leg in C.LEG_NAMES]
        self._stream = self._graph = None
        if wp.get_device(device).is_cuda:
            wp.synchronize_device(device)  # the uploads above, before torch touches them
            self._stream = wp.stream_from_torch(torch.cuda.current_stream(self.tdev))
            if graph:
                self._graph = self._capture()

    def _substeps(self) -> None:
        for _ in range(self.substeps):
            self._mjw.step(self.m, self.d)

    def _capture(self) -> Any:
        """The substeps recorded as a CUDA graph.

        Torch's default stream cannot be captured, so the graph is recorded on a stream
        of its own; it is replayed on torch's stream (:meth:`step`).
        """
        wp = self._wp
        with wp.ScopedDevice(self.device), wp.ScopedStream(wp.Stream(self.device)):
            with wp.ScopedCapture() as capture:
                self._substeps()
        return capture.graph

    def step(self) -> None:
        """``substeps`` physics steps, on torch's current CUDA stream when on a GPU.

        Sharing torch's stream orders Warp's work after the torch writes to
        ``ctrl``/``qpos`` and before the reads of the results, without host syncs.
        """
        wp = self._wp
        if self._graph is not None:
            wp.capture_launch(self._graph, stream=self._stream)
            return
        with wp.ScopedDevice(self.device):
            if self._stream is None:
                self._substeps()
                return
            with wp.ScopedStream(self._stream):
                self._substeps()

    def commit(self, mask: Any) -> None:
        """Nothing to do: the parameter tensors are the simulator's own arrays."""

    def trunk_rot(self) -> Any:
        """``(n, 3, 3)`` trunk orientation (B -> world)."""
        if self._xmat is None:
            return quat_to_mat(self._xquat[:, self._trunk], torch)
        return self._xmat[:, self._trunk]

    def foot_z(self) -> Any:
        """``(n, 4)`` foot-sphere centre heights, m, in ``LEG_NAMES`` order."""
        return self._geom_xpos[:, self._feet, 2]

    def force(self) -> Any:
        """``(n, nu)`` actuator forces, N m."""
        return self._force


def sensors_xml() -> str:
    """The sensors :class:`RolloutPhysics` reads: trunk quaternion, foot positions, forces."""
    feet = "".join(f'<framepos objtype="geom" objname="go2_{leg}_foot"/>' for leg in C.LEG_NAMES)
    forces = "".join(f'<actuatorfrc actuator="go2_{j}"/>' for j in C.JOINT_NAMES)
    return f'<sensor><framequat objtype="xbody" objname="go2"/>{feet}{forces}</sensor>'


class RolloutPhysics:
    """MuJoCo's threaded C ``rollout`` on the CPU, one model copy per world.

    Args:
        mjm: The locomotion model with :func:`sensors_xml` added.
        n: Worlds.
        substeps: Physics steps per :meth:`step`.
        threads: CPU threads of the rollout pool.
        dtype: Torch dtype of the tensors: float32 (the locomotion task's), or float64 to
            keep MuJoCo's state unrounded between steps (the navigation env's legged
            body, which matches the single env's MuJoCo run to float64 rounding).
    """

    def __init__(
        self,
        mjm: mujoco.MjModel,
        n: int,
        substeps: int,
        threads: int,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        from mujoco import rollout

        if mjm.nsensor != 1 + 4 + mjm.nu:
            raise ValueError("RolloutPhysics needs the model built with sensors_xml()")
        self.tdev, self.substeps = torch.device("cpu"), substeps
        self._models = [copy.deepcopy(mjm) for _ in range(n)]
        self._datas = [mujoco.MjData(mjm) for _ in range(threads)]
        self._pool = rollout.Rollout(nthread=threads)
        mjd = _initial_data(mjm)
        f = lambda x: torch.tensor(np.array(x), dtype=dtype)  # noqa: E731
        tile = lambda x: f(x)[None].repeat(n, *([1] * np.ndim(x)))  # noqa: E731
        self.qpos, self.qvel, self.ctrl = tile(mjd.qpos), tile(mjd.qvel), tile(mjd.ctrl)
        self.warm = torch.zeros(n, mjm.nv, dtype=dtype)
        self.friction, self.mass = tile(mjm.geom_friction), tile(mjm.body_mass)
        self.gain, self.bias = tile(mjm.actuator_gainprm), tile(mjm.actuator_biasprm)
        # float64 buffers that rollout reads and writes, reused every step
        self._start = np.zeros((n, 1 + mjm.nq + mjm.nv))
        self._ctrl = np.zeros((n, substeps, mjm.nu))
        self._warm = np.zeros((n, mjm.nv))
        self._state = np.zeros((n, substeps, 1 + mjm.nq + mjm.nv))
        self._sensors = np.zeros((n, substeps, mjm.nsensordata))
        self._nq, self._nu = mjm.nq, mjm.nu
        self._last = torch.zeros(n, mjm.nsensordata, dtype=dtype)

    def commit(self, mask: Any) -> None:
        """Copy the parameter tensors of the worlds where ``mask`` is true into their models."""
        for i in mask.nonzero()[:, 0].tolist():
            m = self._models[i]
            m.geom_friction[:] = self.friction[i].numpy()
            m.body_mass[:] = self.mass[i].numpy()
            m.actuator_gainprm[:] = self.gain[i].numpy()
            m.actuator_biasprm[:] = self.bias[i].numpy()

    def step(self) -> None:
        """``substeps`` physics steps of every world from ``qpos``/``qvel`` under ``ctrl``."""
        nq = self._nq
        self._start[:, 1 : 1 + nq] = self.qpos.numpy()  # column 0, the time, stays 0
        self._start[:, 1 + nq :] = self.qvel.numpy()
        self._ctrl[:] = self.ctrl.numpy()[:, None]
        self._warm[:] = self.warm.numpy()
        self._pool.rollout(
            self._models,
            self._datas,
            self._start,
            self._ctrl,
            nstep=self.substeps,
            initial_warmstart=self._warm,
            state=self._state,
            sensordata=self._sensors,
        )
        last = torch.from_numpy(self._state[:, -1]).to(self.qpos.dtype)
        self.qpos.copy_(last[:, 1 : 1 + nq])
        self.qvel.copy_(last[:, 1 + nq :])
        self._last.copy_(torch.from_numpy(self._sensors[:, -1]))

    def trunk_rot(self) -> Any:
        """``(n, 3, 3)`` trunk orientation (B -> world), from the quaternion sensor."""
        return quat_to_mat(self._last[:, :4], xp=torch)

    def foot_z(self) -> Any:
        """``(n, 4)`` foot-sphere centre heights, m, in ``LEG_NAMES`` order."""
        return self._last[:, 4:16].reshape(-1, 4, 3)[..., 2]

    def force(self) -> Any:
        """``(n, nu)`` actuator forces, N m."""
        return self._last[:, 16 : 16 + self._nu]
