"""The planar world-to-body transform shared by wrappers, planners and baselines."""

from __future__ import annotations

import math

import numpy as np

from pcbf_gym.utils.frames import to_body


def test_point_and_rows_agree_and_extra_columns_are_kept():
    pose = np.array([1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(to_body(np.array([1.0, 3.0]), pose), (1.0, 0.0), atol=1e-12)
    rows = np.array([[1.0, 3.0, 0.25], [0.0, 2.0, -1.0]])
    out = to_body(rows, pose)
    np.testing.assert_allclose(out, [[1.0, 0.0, 0.25], [0.0, 1.0, -1.0]], atol=1e-12)
    assert rows[0, 0] == 1.0  # the input is not modified


def test_quat_to_mat_numpy_and_torch_match_scipy():
    import torch
    from scipy.spatial.transform import Rotation

    from pcbf_gym.utils.frames import quat_to_mat

    q = np.random.default_rng(0).normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    want = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # scipy: (x, y, z, w)
    np.testing.assert_allclose(quat_to_mat(q), want, atol=1e-12)
    got = quat_to_mat(torch.as_tensor(q), xp=torch)
    np.testing.assert_allclose(got.numpy(), want, atol=1e-12)
    assert quat_to_mat(np.array([1.0, 0, 0, 0])).tolist() == np.eye(3).tolist()
