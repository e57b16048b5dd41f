"""Filter + tracker + lagged vehicle in a closed loop, with 0.2 m position noise."""

import math

import numpy as np
import pytest

PATHS = {
    # name: (builder kwargs, start pose)
    "sine-8mps": ("sine", dict(length_m=250.0, amplitude_m=3.0, wavelength_m=40.0, speed_m_s=8.0)),
    "sine-6mps": ("sine", dict(length_m=200.0, amplitude_m=2.0, wavelength_m=25.0, speed_m_s=6.0)),
    "hairpin": ("hairpin", dict(leg_m=60.0, gap_m=12.0, speed_m_s=4.0)),
    "straight-10mps": ("straight", dict(length_m=150.0, speed_m_s=10.0)),
}


@pytest.mark.parametrize("name", sorted(PATHS))
def test_cross_track_rms_within_0_3_m_under_0_2_m_noise(paths, name):
    builder, kw = PATHS[name]
    traj = getattr(paths, builder)(v_end=0.0, **kw)
    start = (0.0, 0.0, float(traj.heading_rad[0]))
    for seed in (1, 2):
        cte, final, cmd = paths.drive_with_filter(traj, start, seed)
        # The issue asks for <= 0.3 m in SITL; here, the parts alone, 0.03-0.06 m.
        assert np.sqrt(np.mean(cte**2)) <= 0.15, (name, seed)
        # It got to the end and stopped there.
        assert cmd.arrived
        assert math.dist(final[:2], (traj.x_m[-1], traj.y_m[-1])) < 0.6
        assert final[3] < 0.05


@pytest.mark.parametrize("turn_deg", [30.0, 60.0])
def test_a_corner_of_a_few_centimetres_is_driven_without_circling(paths, turn_deg):
    # a 4 cm radius corner (curvature 25 1/m) driven at 0.5 m/s: the wavelength bound
    # alone would put the reference 6 cm ahead (0.25 * 2 pi / 25), the law chases it and
    # swings 0.18-0.30 m off the path; with the 0.5 m floor the corner is cut by < 0.1 m
    traj = paths.kink(turn_deg, speed_m_s=0.5, v_end=0.0)
    assert np.abs(traj.curvature_1_m).max() == pytest.approx(25.0)
    log = paths.drive(traj, (0.0, 0.0, 0.0), duration_s=40.0, speed0=0.5)
    assert np.abs(log["cte"]).max() < 0.1
    assert log["arrived"][-1]
