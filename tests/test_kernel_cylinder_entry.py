"""A coarse step into a cylinder wrap enters on the side it really crossed (issue 8 item 1's
defect, found again in the general cylinder kernel of issue 9).

Hand-derived case (radius 1): p0 at polar angle 0, p1 at angle theta1, both 3 from the axis, so
each tangent half-angle is gamma = acos(1/3) = 1.2310 rad and the straight segment clears the
circle while |theta1| <= 2 gamma = 2.4619 rad. From theta1 = 2.3 (straight) a step to 3.5 rad
cuts the circle: continuously the segment wraps on the + side with alpha = 3.5 - 2.4619 =
1.0381 rad. Taken in (-pi, pi], theta1 = 3.5 - 2 pi = -2.7832 looks like an entry on the - side
with alpha = 0.3213 rad (below max_step_rad: it would pass silently).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wrapjax as wj
from wrapjax._src.kernels import cylinder
from wrapjax._src.kernels.surface import WrapSegmentState

GAMMA = math.acos(1.0 / 3.0)


def _pt(theta, z=0.0):
    return jnp.asarray([3.0 * math.cos(theta), 3.0 * math.sin(theta), z])


def _straight():
    return WrapSegmentState(
        jnp.asarray(0, jnp.int32), jnp.asarray(0, jnp.int32), jnp.asarray(0.0), jnp.asarray(True)
    )


def test_kernel_entry_uses_the_lifted_angle():
    p0 = _pt(0.0)
    t = cylinder.transition(
        _straight(), p0, _pt(3.5), 1.0, math.pi / 2, prev_p0=p0, prev_p1=_pt(2.3)
    )
    assert int(t.state.side) == 1
    assert float(t.state.angle) == pytest.approx(3.5 - 2 * GAMMA, abs=1e-12)
    assert not bool(t.ambiguous)
    # Dense steps along the same motion reach the same state.
    s, prev = _straight(), _pt(2.3)
    for th in np.linspace(2.3, 3.5, 121)[1:]:
        s = cylinder.transition(s, p0, _pt(th), 1.0, math.pi / 2, prev_p0=p0, prev_p1=prev).state
        prev = _pt(th)
    assert int(s.side) == 1
    assert float(s.angle) == pytest.approx(3.5 - 2 * GAMMA, abs=1e-12)


def test_kernel_wrapped_step_takes_the_nearest_branch():
    """Wrapped + with alpha = 0.2 at theta1 = 2 gamma + 0.2; theta1 = -2.6 is, on the + side,
    alpha = -2.6 - 2 gamma + 2 pi k: k = 1 gives 1.2213 rad, nearest 0.2 (k = 0 gives -5.06, a
    release and entry the other way, 1.4 rad further): the cable stays on the + side."""
    p0 = _pt(0.0)
    th0 = 2 * GAMMA + 0.2
    s0 = WrapSegmentState(
        jnp.asarray(1, jnp.int32), jnp.asarray(0, jnp.int32), jnp.asarray(0.2), jnp.asarray(True)
    )
    t = cylinder.transition(s0, p0, _pt(-2.6), 1.0, math.inf, prev_p0=p0, prev_p1=_pt(th0))
    assert int(t.state.side) == 1
    assert float(t.state.angle) == pytest.approx(-2.6 - 2 * GAMMA + 2 * math.pi, abs=1e-12)


XML = """
<mujoco>
  <worldbody>
    <geom name="cyl" type="cylinder" size="1 2" pos="0 0 0"/>
    <site name="s0" pos="3 0 0.1"/>
    <body name="arm">
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
      <joint name="spin" type="hinge" axis="0 0 1" pos="0 0 0"/>
      <site name="s1" pos="3 0 0.4"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="t">
      <site site="s0"/>
      <geom geom="cyl"/>
      <site site="s1"/>
    </spatial>
  </tendon>
</mujoco>
"""


@pytest.mark.slow
def test_tendon_rollout_coarse_step_equals_dense():
    """Through the general model: one hinge step 2.3 -> 3.0 rad (the wrap begins at
    2 acos(1/3) = 2.46 rad) equals 120 small steps, and the step certificate accepts it. A
    1.2 rad step (2.3 -> 3.5) still lands in the dense state, but it is beyond what the
    conservative certificate proves for a coaxial hinge (about 0.95 rad), so it is flagged."""
    model = wj.load_mjcf(XML)
    s0 = wj.tendon_state(model, jnp.asarray([2.3]))
    assert int(s0.side[0]) == 0  # straight at 2.3 rad (MuJoCo's choice too)
    roll = jax.jit(wj.tendon_rollout)
    for end, certified in ((3.0, True), (3.5, False)):
        _, coarse = roll(model, jnp.asarray([[2.3], [end]]), s0)
        _, dense = roll(model, jnp.linspace(2.3, end, 121)[:, None], s0)
        assert bool(dense.valid[-1, 0])
        assert bool(coarse.valid[-1, 0]) is certified
        assert int(coarse.side[-1, 0]) == int(dense.side[-1, 0]) != 0
        np.testing.assert_allclose(coarse.length[-1], dense.length[-1], rtol=1e-13)
        np.testing.assert_allclose(coarse.angle[-1], dense.angle[-1], rtol=1e-13)
