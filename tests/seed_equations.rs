//! The seed's equations by value: eq. 7 and eq. 9 on hand-worked cases, the general closed
//! form with ty and py non-zero, the eq. 8 typo, and the invariants of the geometry.

use crate::common;

use glam::{DMat4, DVec3, DVec4};
use pantilt::{AngleUnit, Rig, Sample};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu("eq7_without_translations", eq7_without_translations),
        common::cpu("eq9_with_tx_tz_px_pz", eq9_with_tx_tz_px_pz),
        common::cpu("general_form_keeps_ty_and_py", general_form_keeps_ty_and_py),
        common::cpu(
            "eq8_typo_row2_col3_is_minus_sin_alpha_sin_beta",
            eq8_typo_row2_col3_is_minus_sin_alpha_sin_beta,
        ),
        common::cpu(
            "every_point_is_d_from_the_tilt_pivot_along_the_beam",
            every_point_is_d_from_the_tilt_pivot_along_the_beam,
        ),
        common::cpu(
            "positive_pan_turns_right_and_positive_tilt_raises",
            positive_pan_turns_right_and_positive_tilt_raises,
        ),
        common::cpu(
            "units_and_calibration_map_raw_values",
            units_and_calibration_map_raw_values,
        ),
    ]
}

const EPS: f64 = 1e-12;

fn close(a: DVec3, b: DVec3, what: &str) {
    assert!(
        (a - b).length() < EPS,
        "{what}: {a} vs {b}, difference {}",
        (a - b).length()
    );
}

fn deg(rig: Rig) -> Rig {
    Rig {
        angle_unit: Some(AngleUnit::Deg),
        ..rig
    }
}

fn eq7_without_translations() {
    // d = 2, α = 30°, β = 60°: x = 2·cos30·cos60 = √3/2, y = 2·sin30·cos60 = 1/2,
    // z = 2·sin60 = √3.
    let rig = Rig::default();
    let (a, b) = (30f64.to_radians(), 60f64.to_radians());
    let want = DVec3::new(3f64.sqrt() / 2.0, 0.5, 3f64.sqrt());
    close(rig.point(2.0, a, b), want, "closed form");
    close(
        (rig.m_scan(a, b) * DVec4::new(2.0, 0.0, 0.0, 1.0)).truncate(),
        want,
        "matrix product",
    );
}

fn eq9_with_tx_tz_px_pz() {
    // Eq. 9 (ty = py = 0): d = 1, α = 90°, β = 0, t = (0.1, 0, 0.2), p = (0.3, 0, 0.4):
    // x = 0 + 0 + 0.3, y = 1·1 + 1·0.1 = 1.1, z = 0 + 0.2 + 0.4 = 0.6.
    let rig = deg(Rig {
        tilt_translation: [0.1, 0.0, 0.2],
        pan_translation: [0.3, 0.0, 0.4],
        ..Rig::default()
    });
    let want = DVec3::new(0.3, 1.1, 0.6);
    close(rig.point(1.0, 90f64.to_radians(), 0.0), want, "closed form");
    let m = rig.m_scan(90f64.to_radians(), 0.0);
    close(
        (m * DVec4::new(1.0, 0.0, 0.0, 1.0)).truncate(),
        want,
        "matrix",
    );

    // And eq. 9 as printed, for a general angle pair.
    let (a, b, d) = (0.7f64, -0.3f64, 3.5f64);
    let eq9 = DVec3::new(
        d * a.cos() * b.cos() + a.cos() * 0.1 + 0.3,
        d * a.sin() * b.cos() + a.sin() * 0.1,
        d * b.sin() + 0.2 + 0.4,
    );
    close(rig.point(d, a, b), eq9, "eq. 9");
}

fn general_form_keeps_ty_and_py() {
    // α = 90°, β = 0, d = 1, t = (0, 0.5, 0), p = (0, 0.25, 0): the tilt bracket's sideways
    // offset turns with the pan: x = −sin α·ty = −0.5, y = 1 + 0.25.
    let rig = Rig {
        tilt_translation: [0.0, 0.5, 0.0],
        pan_translation: [0.0, 0.25, 0.0],
        ..Rig::default()
    };
    let a = 90f64.to_radians();
    close(
        rig.point(1.0, a, 0.0),
        DVec3::new(-0.5, 1.25, 0.0),
        "hand-worked",
    );
    // The literal product agrees with the closed form everywhere.
    let rig = Rig {
        tilt_translation: [0.03, -0.02, 0.05],
        pan_translation: [0.01, 0.04, -0.07],
        ..Rig::default()
    };
    for (a, b, d) in [(0.1, 0.2, 1.0), (-2.5, 1.2, 7.0), (3.0, -1.5, 0.3)] {
        let m = rig.m_scan(a, b);
        close(
            (m * DVec4::new(d, 0.0, 0.0, 1.0)).truncate(),
            rig.point(d, a, b),
            "product",
        );
    }
}

fn eq8_typo_row2_col3_is_minus_sin_alpha_sin_beta() {
    let rig = Rig::default();
    let (a, b) = (0.4f64, 0.9f64);
    let m: DMat4 = rig.m_scan(a, b);
    // glam indexes col(c).row(r); row 2, column 3 of the seed (1-based) is row 1, col 2.
    let got = m.col(2)[1];
    assert!((got - (-a.sin() * b.sin())).abs() < EPS, "got {got}");
    assert!(
        (got - a.sin() * b.cos()).abs() > 0.1,
        "eq. 8 as printed would give sin α cos β"
    );
}

fn every_point_is_d_from_the_tilt_pivot_along_the_beam() {
    let rig = Rig {
        tilt_translation: [0.03, -0.02, 0.05],
        pan_translation: [0.01, 0.04, -0.07],
        ..Rig::default()
    };
    for i in 0..200 {
        let a = -7.0 + i as f64 * 0.07;
        let b = -3.0 + i as f64 * 0.031;
        let d = 0.01 + i as f64 * 0.5;
        let x = rig.point(d, a, b);
        let o = rig.pivot(a);
        // o(α) = R_pan(α)·t + p, written out here independently of the rig's matrices.
        let t = DVec3::from(rig.tilt_translation);
        let o_hand = DVec3::new(
            a.cos() * t.x - a.sin() * t.y,
            a.sin() * t.x + a.cos() * t.y,
            t.z,
        ) + DVec3::from(rig.pan_translation);
        close(o, o_hand, "pivot");
        assert!(((x - o).length() - d).abs() < 1e-9, "|X' − o| = |d|");
        close((x - o) / d, Rig::beam_direction(a, b), "beam direction");
    }
}

fn positive_pan_turns_right_and_positive_tilt_raises() {
    let rig = Rig::default();
    let right = rig.point(1.0, 0.1, 0.0);
    assert!(right.y > 0.0, "positive α turns toward +y (right)");
    let up = rig.point(1.0, 0.0, 0.1);
    assert!(up.z > 0.0, "positive β raises toward +z");
}

fn units_and_calibration_map_raw_values() {
    let rig = Rig {
        angle_unit: Some(AngleUnit::Deg),
        distance_unit: Some(pantilt::DistanceUnit::Cm),
        pan_scale: -0.5,
        pan_offset: 10.0,
        tilt_offset: -5.0,
        distance_offset: 0.02,
        ..Rig::default()
    };
    let (d, a, b) = rig.physical(&Sample::new(150.0, 40.0, 5.0));
    assert!((d - 1.52).abs() < 1e-12);
    assert!((a - (-10f64).to_radians()).abs() < 1e-12);
    assert!(b.abs() < 1e-12);
}
