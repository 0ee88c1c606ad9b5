import pytest

from minesar.sim.rewards import RewardParams, uav_terms, ugv_terms

P = RewardParams()
LIT = RewardParams(shaping="literal")
BASE = dict(x_cross=30.0, d_cross=9.0)


def u(p=P, **kw):
    args = dict(x_prev=10.0, x=10.5, d_prev=25.0, d_t=24.6, arrived=False, collided=False, **BASE)
    args.update(kw)
    return uav_terms(p, **args)


def g(p=P, **kw):
    args = dict(x_prev=10.0, x=10.5, d_prev=25.0, d_t=24.6, d_to_uav=10.0, theta_2=4.0, x_uav=15.0,
                arrived=False, collided=False, **BASE)
    args.update(kw)
    return ugv_terms(p, **args)


def test_uav_each_term():
    assert u(arrived=True)["arrive"] == 7000 and u()["arrive"] == 0
    assert u(collided=True)["collision"] == -7000 and u()["collision"] == 0
    assert u()["forward"] == 0.5
    assert u(x=9.5)["forward"] == 0.0                    # moving back
    assert u(x_prev=30.5, x=31.0)["forward"] == 0.0      # past the fork
    assert u()["time"] == -0.1
    assert u()["approach"] == 0.0                        # before the fork: no approach term


def test_uav_potential_approach_pays_the_change():
    t = u(x_prev=31.0, x=31.5, d_prev=8.0, d_t=7.0)
    assert t["approach"] == pytest.approx(5000 * ((9 - 7) / 9 - (9 - 8) / 9))
    # a round trip pays nothing: no reward for hovering
    a = u(x_prev=31.0, x=31.5, d_prev=8.0, d_t=7.0)["approach"]
    b = u(x_prev=31.5, x=31.0, d_prev=7.0, d_t=8.0)["approach"]
    assert a + b == pytest.approx(0.0)
    # from the fork centre to the victim totals alpha
    assert u(x_prev=30.01, x=36.0, d_prev=9.0, d_t=0.0)["approach"] == pytest.approx(5000.0)


def test_uav_literal_pays_every_step():
    t = u(LIT, x_prev=31.5, x=31.5, d_prev=3.0, d_t=3.0)
    assert t["approach"] == pytest.approx(5000 * 6 / 9)


def test_ugv_each_term():
    assert g(arrived=True)["arrive"] == 3000
    assert g(collided=True)["collision"] == -15000
    assert g(d_to_uav=3.9)["distance"] == 5 and g(d_to_uav=4.1)["distance"] == 0
    assert g(x=16.0, x_uav=15.0)["follow"] == -20 and g()["follow"] == 0
    assert g()["time"] == -0.1


def test_ugv_progress_potential_and_literal():
    assert g()["progress"] == pytest.approx(4000 * 0.5 / 30)
    total = g(x_prev=0.0, x=30.0, d_t=9.0)["progress"] + g(x_prev=30.0, x=33.0, d_prev=9.0, d_t=0.0)["progress"]
    assert total == pytest.approx(4000 + 8000)
    assert g(LIT)["progress"] == pytest.approx(4000 * 10.5 / 30)
    assert g(LIT, x_prev=31, x=32, d_t=3.0)["progress"] == pytest.approx(4000 + 8000 * 6 / 9)


def test_bad_shaping_refused():
    with pytest.raises(ValueError, match="shaping"):
        RewardParams(shaping="sometimes")
