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


# ---- boundaries and the terms that must be zero (mutation testing)
def _uav(p, **kw):
    from minesar.sim.rewards import uav_terms
    args = dict(x_prev=1.0, x=2.0, d_prev=10.0, d_t=9.0, x_cross=20.0, d_cross=12.0, arrived=False, collided=False)
    args.update(kw)
    return uav_terms(p, **args)


def _ugv(p, **kw):
    from minesar.sim.rewards import ugv_terms
    args = dict(x_prev=1.0, x=2.0, d_prev=10.0, d_t=9.0, x_cross=20.0, d_cross=12.0, d_to_uav=10.0, theta_2=3.0,
                x_uav=5.0, arrived=False, collided=False)
    args.update(kw)
    return ugv_terms(p, **args)


def test_uav_boundaries():
    from minesar.sim.rewards import RewardParams, uav_potential
    p = RewardParams()
    assert uav_potential(20.0, 3.0, 20.0, 12.0) == 0.0          # at the fork: not past it
    assert uav_potential(19.0, 3.0, 20.0, 12.0) == 0.0
    assert uav_potential(20.5, 3.0, 20.0, 12.0) == pytest.approx(0.75)
    assert _uav(p, x_prev=2.0, x=2.0)["forward"] == 0.0          # no progress, no forward reward
    assert _uav(p, x_prev=19.0, x=20.0)["forward"] == 0.0        # reaching the fork is not before it
    assert _uav(p)["forward"] == p.uav_forward
    t = _uav(p)
    assert t["arrive"] == 0.0 and t["collision"] == 0.0 and t["time"] == p.uav_time and t["approach"] == 0.0
    lit = RewardParams(shaping="literal")
    assert _uav(lit, x=20.0)["approach"] == 0.0                  # literal form: only past the fork
    assert _uav(lit, x=19.0)["approach"] == 0.0
    assert _uav(lit, x=21.0, d_t=3.0)["approach"] == pytest.approx(lit.alpha * 0.75)


def test_ugv_boundaries():
    from minesar.sim.rewards import RewardParams, ugv_potential
    p = RewardParams()
    assert ugv_potential(20.0, 12.0, 20.0, 12.0, p) == pytest.approx(p.c_r1)     # at the fork: second form
    assert ugv_potential(10.0, 12.0, 20.0, 12.0, p) == pytest.approx(p.c_r1 / 2)
    t = _ugv(p)
    assert t["arrive"] == 0.0 and t["collision"] == 0.0 and t["distance"] == 0.0 and t["follow"] == 0.0
    assert _ugv(p, arrived=True)["arrive"] == p.ugv_arrive and _ugv(p, collided=True)["collision"] == p.ugv_collision
    assert _ugv(p, d_to_uav=3.0)["distance"] == 0.0 and _ugv(p, d_to_uav=2.9)["distance"] == p.ugv_distance
    assert _ugv(p, x=5.0, x_uav=5.0)["follow"] == 0.0 and _ugv(p, x=5.1, x_uav=5.0)["follow"] == p.ugv_follow


def test_reward_params_from_dict():
    from minesar.sim.rewards import RewardParams
    assert RewardParams.from_dict({"alpha": 10.0, "shaping": "literal"}) == RewardParams(alpha=10.0, shaping="literal")
    assert RewardParams.from_dict({}) == RewardParams()
    with pytest.raises(ValueError, match=r"rewards: unknown key\(s\) \['alfa', 'beta'\]"):
        RewardParams.from_dict({"alfa": 1.0, "beta": 2.0})
    with pytest.raises(ValueError, match="rewards.shaping: 'both' is not one of"):
        RewardParams(shaping="both")
