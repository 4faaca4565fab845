"""Compile-time structure of the kernels: one compiled version where one is meant, same bits."""

import math

import numpy as np

from nasfm.perception.features import obstacle_force
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate
from nasfm.world.geometry import solid_gradient, solid_nearest


def _world():
    return from_specs([generate(t, 0, seed=3) for t in ("A", "B", "D", "K", "L", "M", "Lab")])


def test_solid_gradient_is_the_central_difference_of_the_signed_distance_bit_for_bit():
    solids = _world().solids
    e = 1e-6
    checked = 0
    rng = np.random.default_rng(0)
    for b in range(solids.count.shape[0]):
        for k in range(int(solids.count[b])):
            qx, qy, qz, _ = solid_nearest(solids.arrays, b, k, *rng.uniform(-5, 5, 3))
            for x, y, z in ((qx, qy, qz), (qx + 0.3, qy - 0.2, qz + 0.1)):

                def d(px, py, pz, b=b, k=k):
                    return solid_nearest(solids.arrays, b, k, px, py, pz)[3]

                g = (d(x + e, y, z) - d(x - e, y, z), d(x, y + e, z) - d(x, y - e, z),
                     d(x, y, z + e) - d(x, y, z - e))  # fmt: skip
                n = math.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
                want = (0.0, 0.0, 0.0) if n < 1e-12 else tuple(v / n for v in g)
                assert solid_gradient(solids.arrays, b, k, x, y, z) == want
                checked += 1
    assert checked >= 6


def test_the_obstacle_force_compiles_one_version_of_solid_gradient():
    """On a cold cache (a fresh clone, CI) the parallel kernel's typing compiles solid_gradient
    here (it compiled two versions when the loop index was passed on as it came); a warm cache
    loads the kernel whole."""
    world = _world()
    obstacle_force(world)
    solid_gradient(world.solids.arrays, 0, 0, 0.0, 0.0, 0.0)  # from Python: the same version
    assert len(solid_gradient.signatures) == 1
