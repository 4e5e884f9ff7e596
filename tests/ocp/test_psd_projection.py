"""The PSD projection of the node blocks (`drake_mpfc.ocp.sqp._project_psd`): the nearest
PSD matrix in the Frobenius norm (eigenvalues clipped at the floor), PSD blocks kept as
they are, and the same result whether the eigenvalues are looked at first or eigh runs
on every block (`_NodeProjection`, which switches by what the last stack needed)."""

from __future__ import annotations

import numpy as np
import pytest

from drake_mpfc.ocp.sqp import _NodeProjection, _project_psd


def _stack(n_indefinite, n_psd, m=9, seed=0):
    rng = np.random.default_rng(seed)
    blocks = []
    for k in range(n_indefinite + n_psd):
        V = np.linalg.qr(rng.normal(size=(m, m)))[0]
        lam = rng.uniform(0.1, 10.0, size=m)
        if k < n_indefinite:
            lam[: 1 + k % 3] *= -0.5
        B = (V * lam) @ V.T
        blocks.append(0.5 * (B + B.T))  # exactly symmetric
    return np.array(blocks)


@pytest.mark.parametrize("floor", [0.0, 1e-3])
def test_clipping_is_the_nearest_psd_matrix_and_keeps_psd_blocks(floor):
    H = _stack(4, 3)
    P = _project_psd(H, floor)
    lam, V = np.linalg.eigh(H)
    expected = (V * np.maximum(lam, floor)[..., None, :]) @ np.swapaxes(V, -1, -2)
    np.testing.assert_allclose(P, expected, atol=1e-12)
    assert np.linalg.eigvalsh(P).min() >= floor - 1e-12
    np.testing.assert_array_equal(P[4:], H[4:])  # PSD above the floor: untouched


@pytest.mark.parametrize("n_indefinite, n_psd", [(5, 0), (3, 2), (0, 4)])
def test_eigh_on_every_block_gives_the_same_projection(n_indefinite, n_psd):
    H = _stack(n_indefinite, n_psd, seed=n_indefinite + 10 * n_psd)
    project = _NodeProjection()
    project.every = True  # as after a stack whose blocks all needed it
    np.testing.assert_array_equal(project(H), _project_psd(H))
    assert project.every == (n_psd == 0)


def test_the_node_projection_follows_what_the_last_stack_needed():
    project = _NodeProjection()
    assert not project.every
    mixed, indefinite = _stack(2, 2, seed=1), _stack(4, 0, seed=2)
    np.testing.assert_array_equal(project(indefinite), _project_psd(indefinite))
    assert project.every  # every block clipped: eigh on all next time
    np.testing.assert_array_equal(project(indefinite), _project_psd(indefinite))
    np.testing.assert_array_equal(project(mixed), _project_psd(mixed))
    assert not project.every
    np.testing.assert_array_equal(project(mixed[2:]), mixed[2:])  # all PSD
    assert not project.every
