"""The alignment against GNSS velocity glitches (issue 13, "honest alignment"): an urban receiver's Doppler at a
standstill jumps to 8-16 m/s at a 0.5 m/s sigma. Fixes inside an IMU standstill that do not move are at rest for
the alignment, and the alignment fix's velocity must agree with the IMU's change of velocity from its neighbours;
otherwise the heading is the course of a glitch (seeds 7036, 7038: 110° and 28° wrong at 2° sigma)."""

from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.ins.alignment import align
from fgnav.rotations import R_to_euler
from fgnav.sim.scenarios import build, draw_spec, scenario_config

#: seeds searched for a city car with a standstill start (drawing is cheap)
DRAW_SEEDS = range(1, 201)
#: glitch velocity (north, east, up) [m/s] and the sigma it is reported with [m/s]
GLITCH_VEL_MPS = (-1.1, 8.1, -11.2)
GLITCH_SIGMA_MPS = 0.5
#: heading error allowed, in the alignment's own sigmas
MAX_HEADING_SIGMAS = 3.0


def _city_car():
    seed = next(s for s in DRAW_SEEDS if draw_spec(s).platform == "city-car" and draw_spec(s).standstill_s >= 20.0)
    spec = draw_spec(seed)
    spec = replace(spec, gnss_condition="open-sky", gnss_model="spp",
                   faults=replace(spec.faults, outages=(), outlier_fraction=0.0, cluster=None, jump=None,
                                  time_offset_s=0.0))
    return spec, build(spec)


def _glitched(ds, rows):
    g = ds.gnss.copy()
    for r in rows:
        g.loc[r, S.VEL] = GLITCH_VEL_MPS
        g.loc[r, S.VEL_SIGMA] = GLITCH_SIGMA_MPS
        if S.SPEED in g:
            g.loc[r, S.SPEED] = float(np.hypot(*GLITCH_VEL_MPS[:2]))
    return replace(ds, gnss=g)


def _heading_error_sigmas(ds, init) -> float:
    t = ds.truth[S.T].to_numpy(float)
    psi = np.interp(init.t_s, t, np.unwrap(np.radians(ds.truth["heading_deg"].to_numpy(float))))
    err = float(np.angle(np.exp(1j * (R_to_euler(init.R_ned_b)[2] - psi))))
    return abs(err) / float(init.sigma_att_rad[2])


def test_glitches_at_a_standstill_and_after_the_start_do_not_align_the_heading():
    spec, ds = _city_car()
    cfg = scenario_config(spec, "ekf")
    t_fix = ds.gnss[S.T].to_numpy(float) - float(ds.gnss[S.T].iloc[0])
    clean = align(ds, cfg)
    t_move = clean.info["alignment_fix_time_s"] - float(ds.gnss[S.T].iloc[0])
    at_rest = np.flatnonzero((t_fix > 2.0) & (t_fix < spec.standstill_s - 5.0))[::4]
    first_moving = int(np.flatnonzero(t_fix >= t_move)[0])
    init = align(_glitched(ds, [*at_rest.tolist(), first_moving]), cfg)
    assert init.info["alignment_fix_time_s"] > float(ds.gnss[S.T].iloc[first_moving])
    assert init.info.get("fixes_at_rest", 0) >= at_rest.size
    assert init.info.get("alignment_fixes_disagreeing", 0) >= 1
    assert _heading_error_sigmas(ds, init) <= MAX_HEADING_SIGMAS
    assert _heading_error_sigmas(ds, clean) <= MAX_HEADING_SIGMAS
