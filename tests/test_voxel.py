"""The passive 3D voxel lattice in the shared engine: shape stability and a soft solid's sag."""

import numpy as np
import pytest

from devoevo_gym import Morphology
from devoevo_gym.physics import World
from devoevo_gym.robots import voxel


def settle(body, seconds=3.0):
    world = World([body], gravity=voxel.GRAVITY, noise_std=0.0, noise_keys=[0], dt=voxel.DT, restitution=0.0)
    world.run(round(seconds / voxel.DT))
    return world


def test_lattice_springs():
    pairs, lengths, _ = voxel.lattice_springs((4, 4, 3))
    assert (lengths == 1).sum() == 3 * 4 * 3 + 4 * 3 * 3 + 4 * 4 * 2      # face neighbours
    assert (lengths == 2).sum() == 2 * 4 * 3 + 4 * 2 * 3 + 4 * 4 * 1      # second neighbours
    assert len(np.unique(np.sort(pairs, axis=1), axis=0)) == len(pairs)


def test_lattice_keeps_its_shape_on_the_floor():
    body = voxel.build_body()
    world = settle(body)
    strain = np.abs(world.spring_lengths()[:, 0] / world.rest[:, 0] - 1)
    assert strain.max() < 0.03
    assert np.abs(world.vel).max() < 1e-6                                   # at rest
    height = world.pos[2, :, 0].max() - world.pos[2, :, 0].min()
    assert height == pytest.approx(2 * voxel.VOXEL, rel=0.03)               # 3 layers, centre to centre
    assert world.pos[2, :, 0].min() == pytest.approx(0.5 * voxel.VOXEL, abs=1e-4)


def test_sag_is_proportional_to_mass():
    nominal = 2 * voxel.VOXEL
    sag = {}
    for mass in (1.0, 4.0):
        world = settle(voxel.build_body(Morphology(mass=mass)))
        sag[mass] = nominal - (world.pos[2, :, 0].max() - world.pos[2, :, 0].min())
    assert sag[1.0] > 0
    assert sag[4.0] / sag[1.0] == pytest.approx(4.0, rel=0.15)


def test_bad_sizes():
    with pytest.raises(ValueError, match="sizes"):
        voxel.build_body(sizes=np.zeros(48))
    with pytest.raises(ValueError, match="sizes"):
        voxel.build_body(sizes=np.ones(47))
