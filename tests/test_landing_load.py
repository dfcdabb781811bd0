"""A landing foot's share of its stance force (wbik.core.walking.landing_load): none until the robot's
contact says the foot touched, then ramped in; a bounce keeps it; without measured contacts, all of it."""

from __future__ import annotations

import numpy as np
import pytest

from wbik.core.walking.landing_load import LandingLoad


def test_nothing_until_the_foot_touches_then_a_ramp_a_bounce_keeps_it():
    ld = LandingLoad(2, ramp=0.02)
    dt = 0.005
    np.testing.assert_array_equal(ld.update(dt, [True, True], [True, True]), [1.0, 1.0])  # down from the start
    assert not ld.partial
    ld.update(dt, [False, True], [False, True])                      # foot 0 swings
    assert ld.share[0] == 0.0 and ld.share[1] == 1.0
    for _ in range(3):                                               # planned down, still in the air
        ld.update(dt, [True, True], [False, True])
        assert ld.share[0] == 0.0 and ld.partial
    shares = [ld.update(dt, [True, True], [True, True])[0] for _ in range(6)]  # it touches: 0, ¼, ½, ¾, 1, 1
    np.testing.assert_allclose(shares, [0.0, 0.25, 0.5, 0.75, 1.0, 1.0])
    assert not ld.partial
    ld.update(dt, [True, True], [False, True])                       # a bounce within the stance
    assert ld.share[0] == 1.0
    ld.update(dt, [False, True], [True, True])                       # lift-off (still touching): no force
    assert ld.share[0] == 0.0
    assert ld.partial  # a swinging foot lands on a tick of its own: its λ (0) must reach the torques then


def test_without_measured_contacts_every_planned_stance_foot_has_all_of_it():
    ld = LandingLoad(2)
    ld.update(0.002, [False, True], None)
    np.testing.assert_array_equal(ld.update(0.002, [True, True], None), [1.0, 1.0])
    assert not ld.partial


def test_reset_stands_every_foot_loaded_and_bad_ramps_are_refused():
    ld = LandingLoad(2)
    ld.update(0.002, [False, False], [False, False])
    ld.reset()
    np.testing.assert_array_equal(ld.update(0.002, [True, True], [True, True]), [1.0, 1.0])
    for bad in (-0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            LandingLoad(4, bad)


def test_a_contact_that_never_comes_is_waited_for_only_max_wait():
    """A sensor stuck at "no contact" (or a foot that lands very late): the load ramps in max_wait after the
    planned touch-down all the same, so a stance is never left without its force."""
    ld = LandingLoad(1, ramp=0.02, max_wait=0.06)
    dt = 0.01
    ld.update(dt, [False], [False])
    shares = [float(ld.update(dt, [True], [False])[0]) for _ in range(10)]
    np.testing.assert_allclose(shares, [0, 0, 0, 0, 0, 0, 0, 0.5, 1.0, 1.0], atol=1e-12)
    ld.update(dt, [False], [False])  # the next swing: it waits again
    assert ld.update(dt, [True], [False])[0] == 0.0
    with pytest.raises(ValueError):
        LandingLoad(4, 0.02, float("nan"))
