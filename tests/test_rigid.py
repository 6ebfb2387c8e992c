"""The rigid body held by the multiplier."""

import pytest
import jax
import jax.numpy as jnp
import numpy as np

from fishjax import fluid
from fishjax.grid import Grid
from fishjax.kernels import interpolate, stencil
from fishjax.rigid import (PointCloud, RigidConfig, RigidParams, body_force, disk_points,
                           init_rigid_state, make_rigid_step)


def test_disk_points_cover_the_disk():
    pts, w = disk_points(0.5, 0.05)
    assert abs(w.sum() - np.pi * 0.25) < 1e-12
    assert np.max(np.linalg.norm(pts, axis=1)) < 0.5 and len(pts) > 250


@pytest.mark.slow
def test_towed_cylinder_impulse_and_no_slip():
    """A cylinder towed at (0.3, 0.1) through fluid at rest (no fringe): the fluid's
    momentum equals the impulse the body gave it, to round-off, and the fluid at the body
    points moves with the body."""
    grid = Grid(96, 64, 6.0, 4.0)
    pts, w = disk_points(0.5, grid.hx, centre=(2.0, 2.0))
    config = RigidConfig(flow=fluid.FlowConfig(grid, viscous="explicit"), body=PointCloud(pts, w))
    p = RigidParams(re=jnp.asarray(100.0), dt=jnp.asarray(0.01), velocity=jnp.asarray([0.3, 0.1]))
    step = make_rigid_step(config)

    def body(s, _):
        s = step(s, p)
        return s, body_force(config, s)

    s, forces = jax.jit(lambda s: jax.lax.scan(body, s, None, length=300))(init_rigid_state(config, p))
    momentum = jnp.sum(s.flow.u, axis=(1, 2)) * grid.cell_area
    impulse = -jnp.sum(forces, axis=0) * 0.01
    np.testing.assert_allclose(momentum, impulse, rtol=1e-10)
    assert float(momentum[0]) > 0.5                           # it did push the fluid
    slip = interpolate(stencil(config.kernel, grid, s.x, s.flow.x0), s.flow.u) - p.velocity
    # direct forcing enforces the velocity at the predictor; after the correction the
    # slip is 0.1% in the interior and largest (under 4%) on the outer ring of points
    speed = float(jnp.linalg.norm(p.velocity))
    assert float(jnp.sqrt(jnp.mean(slip**2))) < 0.01 * speed
    assert float(jnp.max(jnp.abs(slip))) < 0.05 * speed
    # the drag opposes the motion once the flow is established
    assert float(jnp.mean(forces[150:, 0])) < 0
