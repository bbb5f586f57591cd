"""Geometry, kinematics and Hertz contact stiffness against published values."""

import math

import pytest

from engine.design import (
    BearingDesign,
    ParameterError,
    characteristic_frequencies,
    characteristic_multiples,
    design_from_json,
    design_to_json,
)
from engine.hertz import (
    RaceContact,
    contact_stiffness,
    contact_stiffness_hamrock_brewe,
    dimensionless_deflection,
    ellipticity,
    race_contacts,
    race_stiffness,
    race_stiffness_hamrock_brewe,
)

INCH = 25.4e-3
# SKF 6205-2RS JEM of the CWRU rig (shared/data/README.md).
CWRU_6205 = BearingDesign(
    ball_count=9, ball_diameter=0.3126 * INCH, pitch_diameter=1.537 * INCH, contact_angle=0.0
)


def test_cwru_defect_factors_match_published_multiples():
    m = characteristic_multiples(CWRU_6205)
    # CWRU's table: BPFI 5.4152, BPFO 3.5848, FTF 0.39828, 2xBSF 4.7135 (x shaft speed)
    assert m["bpfi"] == pytest.approx(5.4152, abs=5e-4)
    assert m["bpfo"] == pytest.approx(3.5848, abs=5e-4)
    assert m["ftf"] == pytest.approx(0.39828, abs=5e-4)
    assert 2 * m["bsf"] == pytest.approx(4.7135, abs=5e-4)


def test_frequencies_in_hz_at_the_readme_speed():
    f = characteristic_frequencies(CWRU_6205, 1796.0)
    # shared/data/README.md table for 1796 rpm
    assert float(f["bpfo"]) == pytest.approx(107.30, abs=0.01)
    assert float(f["bpfi"]) == pytest.approx(162.10, abs=0.01)
    assert float(f["ftf"]) == pytest.approx(11.92, abs=0.01)
    assert float(2 * f["bsf"]) == pytest.approx(141.09, abs=0.01)


def test_paper_bpfo_and_the_default_housing_mode_frequency():
    # docs/MODEL.md section 3: 4 x BPFO(3815 rpm) = 546.3 Hz
    assert 4 * float(characteristic_frequencies(BearingDesign(), 3815.0)["bpfo"]) == pytest.approx(
        546.3, abs=0.05
    )


def test_circular_contact_gives_kappa_one_and_unit_deflection():
    assert ellipticity(0.0) == 1.0
    assert dimensionless_deflection(1.0) == pytest.approx(1.0, abs=1e-12)
    # Two equal balls: F = 0 exactly.
    balls = RaceContact(2 / 0.01, 2 / 0.01, 2 / 0.01, 2 / 0.01)
    assert balls.curvature_difference == 0.0


def test_harris_steel_constant():
    # Harris: for steel (E = 207.9 GPa, nu = 0.3) K = 2.15e5 S^-1/2 delta*^-3/2 N/mm^1.5, S in 1/mm.
    e_star = 207.9e9 / (2 * (1 - 0.3**2))
    s_per_mm = 1.0
    contact = RaceContact(0.5e3, 0.5e3, 0.5e3, 0.5e3)  # S = 2000 /m = 2 /mm, circular
    k_si = race_stiffness(contact, e_star)  # N/m^1.5
    k_mm = k_si * (1e-3) ** 1.5  # N/mm^1.5
    assert k_mm * math.sqrt(contact.curvature_sum * 1e-3 / s_per_mm) == pytest.approx(
        2.15e5, rel=3e-3
    )


def test_ellipticity_solves_the_defining_equation():
    from scipy.special import ellipe, ellipk

    for f in (0.05, 0.5, 0.9, 0.95):
        k = ellipticity(f)
        m = 1 - 1 / k**2
        back = ((k**2 + 1) * ellipe(m) - 2 * ellipk(m)) / ((k**2 - 1) * ellipe(m))
        assert back == pytest.approx(f, rel=1e-9)


def test_exact_and_hamrock_brewe_agree_within_three_percent():
    e_star = 210e9 / (2 * (1 - 0.09))
    for design in (
        BearingDesign(),
        CWRU_6205,
        BearingDesign(groove_conformity_inner=0.53, groove_conformity_outer=0.54),
    ):
        for contact in race_contacts(design):
            exact = race_stiffness(contact, e_star)
            assert race_stiffness_hamrock_brewe(contact, e_star) == pytest.approx(exact, rel=0.03)
        assert contact_stiffness_hamrock_brewe(design) == pytest.approx(
            contact_stiffness(design), rel=0.03
        )


def test_default_contact_stiffness_matches_model_md():
    # docs/MODEL.md section 2: an independent implementation gives 4.189e9 (Hamrock-Brewe 4.241e9)
    assert contact_stiffness(BearingDesign()) == pytest.approx(4.189e9, rel=5e-4)
    assert contact_stiffness_hamrock_brewe(BearingDesign()) == pytest.approx(4.241e9, rel=5e-4)


def test_given_stiffness_overrides_geometry():
    assert contact_stiffness(design_from_json({"contact_stiffness_n_per_m1_5": 1.23e9})) == 1.23e9


def test_design_json_round_trip_and_units():
    d = design_from_json(
        {"ball_diameter_mm": 2.0, "pitch_diameter_mm": 8.0, "contact_angle_deg": 15}
    )
    assert d.ball_diameter == pytest.approx(2e-3)
    assert d.contact_angle == pytest.approx(math.radians(15))
    assert d.moving_mass == pytest.approx(0.76e-3 + 0.5 * 223.28e-3)
    assert design_from_json(design_to_json(d)) == d
    assert design_from_json({}) == BearingDesign()


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"ball_diametre_mm": 1.0}, "ball_diametre_mm"),
        ({"ball_count": "six"}, "ball_count"),
        ({"ball_count": 6.5}, "ball_count"),
        ({"bearing_mass_g": -1.0}, "bearing_mass_g"),
        ({"pitch_diameter_mm": 1.0}, "pitch_diameter_mm"),
        ({"groove_conformity_inner": 0.5}, "groove_conformity_inner"),
        ({"groove_conformity_outer": 0.49}, "groove_conformity_outer"),
        ({"load_n": True}, "load_n"),
    ],
)
def test_design_refusals_name_the_key(data, key):
    with pytest.raises(ParameterError) as info:
        design_from_json(data)
    assert info.value.key == key
    assert key in str(info.value)
