//! Harm: the probability of a severe injury in a crash (spec section 3).
//!
//! Entry points:
//! - [`HarmModel`]: the protected-road-user injury models, selectable by name ([`HarmModel::NAMES`]).
//! - [`delta_v`]: the crash's velocity change of both parties (momentum conservation, plastic crash).
//! - [`impact_angle`], [`Area4`], [`Area12`]: where a party is hit.
//! - [`crash_harm`]: the harm of the ego and of the other party in one hypothetical crash.
//! - [`boundary_harm`]: the harm of hitting the road boundary (a wall of infinite mass).
//! - [`coefficient_table`]: every coefficient as plain data (model name -> (coefficient name, value)),
//!   the one source of truth the Python torch twin reads through the binding.
//!
//! All coefficients live in the `*_COEFFS` tables below; nothing is scattered in code.

use std::f64::consts::PI;

use crate::error::RiskError;

/// sigmoid(z) = 1 / (1 + exp(-z)).
#[inline(always)]
pub fn sigmoid(z: f64) -> f64 {
    // fastmath's exp (within 4e-16 of std's) inlines into the vector builds; std's is a libm call.
    1.0 / (1.0 + crate::fastmath::exp(-z))
}

/// The injury model for protected road users (car, van, truck, bus, unknown vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HarmModel {
    /// Logistic, 4 symmetric areas (front/side/rear), MAIS3+ (the reference's default).
    Lr4s,
    /// Logistic, 4 asymmetric areas (front/left/right/rear), MAIS3+.
    Lr4a,
    /// Logistic, angle ignored, MAIS3+.
    Lr1s,
    /// Logistic, 12 clock areas, symmetric pairs k and 12-k, MAIS3+.
    Lr12s,
    /// Logistic, 12 clock areas, asymmetric, MAIS3+.
    Lr12a,
    /// Reference speed, angle ignored: (dv / v_ref)^e.
    RefSpeedIgnoreAngle,
    /// Reference speed with a reference per symmetric area (front/side/rear), applied per element
    /// (the reference's scalar-overwrite bug is not reproduced).
    RefSpeedReducedSym,
    /// GIDAS, MAIS2+ (protected sigmoid(-5.820 + 0.292 dv); unprotected 1/(1+exp(1.786 - 0.259 dv))).
    Gidas,
}

impl HarmModel {
    /// Every model, in the order of [`HarmModel::NAMES`].
    pub const ALL: [HarmModel; 8] = [
        HarmModel::Lr4s,
        HarmModel::Lr4a,
        HarmModel::Lr1s,
        HarmModel::Lr12s,
        HarmModel::Lr12a,
        HarmModel::RefSpeedIgnoreAngle,
        HarmModel::RefSpeedReducedSym,
        HarmModel::Gidas,
    ];
    /// The accepted names.
    pub const NAMES: &'static [&'static str] = &[
        "lr4s",
        "lr4a",
        "lr1s",
        "lr12s",
        "lr12a",
        "ref_speed_ignore_angle",
        "ref_speed_reduced_sym",
        "gidas",
    ];

    /// The model's name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// Parse a name; `field` is the config field reported in the error.
    pub fn from_name(name: &str, field: &'static str) -> Result<Self, RiskError> {
        Self::NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| Self::ALL[i])
            .ok_or_else(|| RiskError::UnknownName {
                arg: field,
                index: vec![],
                got: name.to_string(),
                allowed: Self::NAMES.to_vec(),
            })
    }

    /// This model's coefficient table.
    pub fn coefficients(self) -> &'static [(&'static str, f64)] {
        match self {
            HarmModel::Lr4s => LR4S_COEFFS,
            HarmModel::Lr4a => LR4A_COEFFS,
            HarmModel::Lr1s => LR1S_COEFFS,
            HarmModel::Lr12s => LR12S_COEFFS,
            HarmModel::Lr12a => LR12A_COEFFS,
            HarmModel::RefSpeedIgnoreAngle => REF_SPEED_IGNORE_ANGLE_COEFFS,
            HarmModel::RefSpeedReducedSym => REF_SPEED_REDUCED_SYM_COEFFS,
            HarmModel::Gidas => GIDAS_COEFFS,
        }
    }

    /// Harm of a protected party with velocity change `dv` (m/s) hit at `angle` (wrapped, rad).
    pub fn protected_harm(self, dv: f64, angle: f64) -> f64 {
        self.protected_harm_at(dv, Bearing::Angle(angle))
    }

    /// [`HarmModel::protected_harm`] with the impact direction given as a [`Bearing`].
    #[inline(always)]
    pub fn protected_harm_at(self, dv: f64, bearing: Bearing) -> f64 {
        let c = self.coefficients();
        match self {
            HarmModel::Lr1s | HarmModel::Gidas => sigmoid(c[0].1 + c[1].1 * dv),
            HarmModel::Lr4s => {
                sigmoid(c[0].1 + c[1].1 * dv + c[2 + Area4::at(bearing).symmetric() as usize].1)
            }
            HarmModel::Lr4a => sigmoid(c[0].1 + c[1].1 * dv + c[2 + Area4::at(bearing) as usize].1),
            HarmModel::Lr12s => {
                sigmoid(c[0].1 + c[1].1 * dv + c[2 + Area12::at(bearing).symmetric()].1)
            }
            HarmModel::Lr12a => {
                sigmoid(c[0].1 + c[1].1 * dv + c[2 + Area12::at(bearing).clock() % 12].1)
            }
            HarmModel::RefSpeedIgnoreAngle => ref_speed(dv, c[0].1, c[1].1),
            HarmModel::RefSpeedReducedSym => {
                ref_speed(dv, c[Area4::at(bearing).symmetric() as usize].1, c[3].1)
            }
        }
    }

    /// Harm of an unprotected party (pedestrian, cyclist, motorcyclist) with velocity change `dv`.
    /// Every model but GIDAS uses the logistic MAIS3+ fit; GIDAS its own MAIS2+ pedestrian fit.
    #[inline(always)]
    pub fn unprotected_harm(self, dv: f64) -> f64 {
        let c = match self {
            HarmModel::Gidas => GIDAS_UNPROTECTED_COEFFS,
            _ => UNPROTECTED_COEFFS,
        };
        sigmoid(c[0].1 + c[1].1 * dv)
    }

    /// Harm of a protected party in a crash with an unprotected one (its velocity change is tiny):
    /// the angle-free model of the family (LR1S for the logistic models, the angle-free
    /// reference-speed model, GIDAS itself).
    #[inline(always)]
    pub fn protected_vs_unprotected_harm(self, dv: f64) -> f64 {
        match self {
            HarmModel::RefSpeedIgnoreAngle | HarmModel::RefSpeedReducedSym => {
                let c = REF_SPEED_IGNORE_ANGLE_COEFFS;
                ref_speed(dv, c[0].1, c[1].1)
            }
            HarmModel::Gidas => HarmModel::Gidas.protected_harm(dv, 0.0),
            _ => HarmModel::Lr1s.protected_harm(dv, 0.0),
        }
    }
}

/// (dv / v_ref)^e below the reference speed, 1 above.
#[inline(always)]
fn ref_speed(dv: f64, v_ref: f64, exponent: f64) -> f64 {
    if dv < v_ref {
        (dv.max(0.0) / v_ref).powf(exponent)
    } else {
        1.0
    }
}

// ---- The coefficient tables (reference: harm_parameters.json of the ETP code, summarised in
// shared/reference/risk-model-reference.md section 2.3). Logistic tables are
// [intercept, slope, area coefficients...] with the front area's coefficient 0.

/// LR4S: intercept, slope, then front, side, rear.
pub const LR4S_COEFFS: &[(&str, f64)] = &[
    ("intercept", -4.457),
    ("slope", 0.177),
    ("front", 0.0),
    ("side", 0.244),
    ("rear", -0.431),
];
/// LR4A: intercept, slope, then front, left (driver) side, right side, rear (in [`Area4`] order).
pub const LR4A_COEFFS: &[(&str, f64)] = &[
    ("intercept", -4.476),
    ("slope", 0.179),
    ("front", 0.0),
    ("left_side", 0.250),
    ("right_side", 0.259),
    ("rear", -0.445),
];
/// LR1S: intercept, slope.
pub const LR1S_COEFFS: &[(&str, f64)] = &[("intercept", -4.591), ("slope", 0.185)];
/// LR12S: intercept, slope, then Imp_12 (front), Imp_1_11, Imp_2_10, Imp_3_9, Imp_4_8, Imp_5_7, Imp_6.
pub const LR12S_COEFFS: &[(&str, f64)] = &[
    ("intercept", -4.620),
    ("slope", 0.189),
    ("imp_12", 0.0),
    ("imp_1_11", 0.209),
    ("imp_2_10", 0.086),
    ("imp_3_9", 0.470),
    ("imp_4_8", -0.259),
    ("imp_5_7", -1.590),
    ("imp_6", -0.118),
];
/// LR12A: intercept, slope, then Imp_12 (front, index 0), Imp_1 ... Imp_11.
pub const LR12A_COEFFS: &[(&str, f64)] = &[
    ("intercept", -4.626),
    ("slope", 0.189),
    ("imp_12", 0.0),
    ("imp_1", -0.039),
    ("imp_2", 0.018),
    ("imp_3", 0.459),
    ("imp_4", -0.125),
    ("imp_5", -1.413),
    ("imp_6", -0.116),
    ("imp_7", -1.782),
    ("imp_8", -0.434),
    ("imp_9", 0.482),
    ("imp_10", 0.142),
    ("imp_11", 0.400),
];
/// Reference speed, angle ignored: v_ref (m/s), exponent.
pub const REF_SPEED_IGNORE_ANGLE_COEFFS: &[(&str, f64)] = &[("v_ref", 51.144), ("exponent", 1.570)];
/// Reference speed per symmetric area: v_ref front, side, rear (m/s), exponent.
pub const REF_SPEED_REDUCED_SYM_COEFFS: &[(&str, f64)] = &[
    ("v_ref_front", 51.287),
    ("v_ref_side", 46.774),
    ("v_ref_rear", 66.956),
    ("exponent", 1.531),
];
/// GIDAS protected (MAIS2+): intercept, slope.
pub const GIDAS_COEFFS: &[(&str, f64)] = &[("intercept", -5.820), ("slope", 0.292)];
/// Unprotected road users, logistic MAIS3+: sigmoid(-3.164 + 0.288 dv).
pub const UNPROTECTED_COEFFS: &[(&str, f64)] = &[("intercept", -3.164), ("slope", 0.288)];
/// GIDAS pedestrians (MAIS2+): 1/(1 + exp(1.786 - 0.259 dv)).
pub const GIDAS_UNPROTECTED_COEFFS: &[(&str, f64)] = &[("intercept", -1.786), ("slope", 0.259)];
/// Road boundary: LR1S at the full ego speed (no mass ratio: the wall has infinite mass).
pub const BOUNDARY_COEFFS: &[(&str, f64)] = LR1S_COEFFS;

/// Every coefficient table as plain data, in a fixed order: the models of [`HarmModel::NAMES`], then
/// `"unprotected"`, `"gidas_unprotected"` and `"boundary"`. The binding turns it into a Python
/// `dict[str, dict[str, float]]`.
///
/// # Example
/// ```
/// let table = riskcore::harm::coefficient_table();
/// let (name, coeffs) = &table[0];
/// assert_eq!(*name, "lr4s");
/// assert_eq!(coeffs[0], ("intercept", -4.457));
/// ```
pub fn coefficient_table() -> Vec<(&'static str, &'static [(&'static str, f64)])> {
    let mut out: Vec<(&'static str, &'static [(&'static str, f64)])> = HarmModel::ALL
        .iter()
        .map(|m| (m.name(), m.coefficients()))
        .collect();
    out.push(("unprotected", UNPROTECTED_COEFFS));
    out.push(("gidas_unprotected", GIDAS_UNPROTECTED_COEFFS));
    out.push(("boundary", BOUNDARY_COEFFS));
    out
}

/// Harm of hitting the road boundary at speed `speed`: sigmoid(-4.591 + 0.185 |v|).
pub fn boundary_harm(speed: f64) -> f64 {
    sigmoid(BOUNDARY_COEFFS[0].1 + BOUNDARY_COEFFS[1].1 * speed.abs())
}

/// Wrap an angle into (-π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    // fmod returns its argument unchanged when |a| < 2π: skip the call then (same bits).
    let mut w = if a.abs() < 2.0 * PI {
        a
    } else {
        a % (2.0 * PI)
    }; // in (-2π, 2π)
    if w > PI {
        w -= 2.0 * PI;
    } else if w <= -PI {
        w += 2.0 * PI;
    }
    w
}

/// The impact angle of a party: the direction to the other party relative to the own heading,
/// wrapped into (-π, π] (0 = dead ahead, positive = left).
#[inline]
pub fn impact_angle(own: [f64; 2], own_yaw: f64, other: [f64; 2]) -> f64 {
    wrap_angle((other[1] - own[1]).atan2(other[0] - own[0]) - own_yaw)
}

/// Where the other party of a crash lies, seen from the own party.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bearing {
    /// The impact angle (wrapped into (-π, π], 0 = dead ahead, positive = left), as
    /// [`impact_angle`] gives it.
    Angle(f64),
    /// The other party's offset in the own frame (x along the own heading, y to its left), not
    /// necessarily of unit length: the impact areas follow from comparisons, with no `atan2`.
    Local([f64; 2]),
}

impl Bearing {
    /// The bearing of `other` from `own` whose heading is (cos, sin) = `heading`: the same area as
    /// [`impact_angle`] gives (up to rounding at the area boundaries), coincident centres included.
    #[inline(always)]
    pub fn between(own: [f64; 2], heading: [f64; 2], other: [f64; 2]) -> Bearing {
        let (mut dx, dy) = (other[0] - own[0], other[1] - own[1]);
        if dx == 0.0 && dy == 0.0 {
            // Coincident centres: the world +x direction, as [`impact_angle`]'s atan2(0, 0) = 0 has
            // it (so the area depends on the own heading, as in the reference).
            dx = 1.0;
        }
        Bearing::Local([
            heading[0] * dx + heading[1] * dy,
            -heading[1] * dx + heading[0] * dy,
        ])
    }
}

/// The 4 impact areas, with the inequalities exactly as the reference codes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Area4 {
    /// -45° < α < 45°.
    Front = 0,
    /// 45° <= α < 135° (the driver's side).
    LeftSide = 1,
    /// -135° < α <= -45°.
    RightSide = 2,
    /// Everything else.
    Rear = 3,
}

impl Area4 {
    /// Classify a wrapped angle (rad).
    pub fn of(angle: f64) -> Area4 {
        // Compared in radians against the degree thresholds converted once (no round trip).
        let (d45, d135) = (45f64.to_radians(), 135f64.to_radians());
        if -d45 < angle && angle < d45 {
            Area4::Front
        } else if d45 <= angle && angle < d135 {
            Area4::LeftSide
        } else if -d135 < angle && angle <= -d45 {
            Area4::RightSide
        } else {
            Area4::Rear
        }
    }

    /// Classify a [`Bearing`]. For a local offset (x, y) the reference's angle inequalities become
    /// comparisons (45° is where |x| = |y|): front x > |y|; left y >= x and y > -x; right
    /// x <= -y and x > y; rear otherwise. They agree with [`Area4::of`] of the offset's angle except
    /// within rounding of the 45° lines; the zero offset (coincident centres) is the front, as
    /// atan2(0, 0) = 0 is.
    #[inline(always)]
    pub fn at(bearing: Bearing) -> Area4 {
        match bearing {
            Bearing::Angle(a) => Area4::of(a),
            Bearing::Local([x, y]) => {
                if x > y.abs() || (x == 0.0 && y == 0.0) {
                    Area4::Front
                } else if y >= x && y > -x {
                    Area4::LeftSide
                } else if x <= -y && x > y {
                    Area4::RightSide
                } else {
                    Area4::Rear
                }
            }
        }
    }

    /// 0 front, 1 side, 2 rear.
    pub fn symmetric(self) -> u8 {
        match self {
            Area4::Front => 0,
            Area4::LeftSide | Area4::RightSide => 1,
            Area4::Rear => 2,
        }
    }
}

/// The 12 clock areas (30° sectors), with the inequalities exactly as the reference codes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Area12(u8);

impl Area12 {
    /// Classify a wrapped angle (rad): 12 front (-15°, 15°); left [15, 45) -> 11 ... [135, 165) -> 7;
    /// right (-45, -15] -> 1 ... (-165, -135] -> 5; 6 otherwise (the rear).
    pub fn of(angle: f64) -> Area12 {
        let deg = |d: f64| d.to_radians();
        if -deg(15.0) < angle && angle < deg(15.0) {
            return Area12(12);
        }
        if angle > 0.0 {
            for (i, clock) in (7..=11).rev().enumerate() {
                let lo = 15.0 + 30.0 * i as f64;
                if deg(lo) <= angle && angle < deg(lo + 30.0) {
                    return Area12(clock);
                }
            }
        } else {
            for (i, clock) in (1..=5).enumerate() {
                let hi = -15.0 - 30.0 * i as f64;
                if deg(hi - 30.0) < angle && angle <= deg(hi) {
                    return Area12(clock);
                }
            }
        }
        Area12(6)
    }

    /// Classify a [`Bearing`] (a local offset through one `atan2`, no wrapping needed).
    #[inline]
    pub fn at(bearing: Bearing) -> Area12 {
        match bearing {
            Bearing::Angle(a) => Area12::of(a),
            Bearing::Local([x, y]) => Area12::of(y.atan2(x)),
        }
    }

    /// The clock position 1..=12.
    pub fn clock(self) -> usize {
        self.0 as usize
    }

    /// Index into the symmetric table: 0 = Imp_12, 1 = Imp_1_11, ..., 5 = Imp_5_7, 6 = Imp_6.
    pub fn symmetric(self) -> usize {
        match self.0 {
            12 => 0,
            6 => 6,
            k if k < 6 => k as usize,
            k => 12 - k as usize,
        }
    }
}

/// Velocity changes of both parties in a perfectly plastic crash:
/// dv_a = m_b/(m_a+m_b) |v_a - v_b|, dv_b = m_a/(m_a+m_b) |v_a - v_b| (paper eq. 4).
///
/// # Example
/// ```
/// // Equal masses, head-on at 10 m/s each: both change velocity by 10 m/s.
/// let (a, b) = riskcore::harm::delta_v([10.0, 0.0], 1500.0, [-10.0, 0.0], 1500.0);
/// assert!((a - 10.0).abs() < 1e-12 && (b - 10.0).abs() < 1e-12);
/// ```
#[inline(always)]
pub fn delta_v(vel_a: [f64; 2], mass_a: f64, vel_b: [f64; 2], mass_b: f64) -> (f64, f64) {
    // sqrt rather than hypot (a libm call): speeds cannot overflow the squares.
    let (rx, ry) = (vel_a[0] - vel_b[0], vel_a[1] - vel_b[1]);
    let rel = (rx * rx + ry * ry).sqrt();
    let total = mass_a + mass_b;
    (mass_b / total * rel, mass_a / total * rel)
}

/// One party of a hypothetical crash.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Party {
    /// Centre position (m).
    pub position: [f64; 2],
    /// Heading (rad).
    pub yaw: f64,
    /// Velocity vector (m/s).
    pub velocity: [f64; 2],
    /// Mass (kg, > 0).
    pub mass: f64,
    /// Protected road user (vehicle) or not.
    pub protected: bool,
}

/// Harms (H_ego, H_other) of a crash between the ego and another party (spec section 3).
///
/// # Example
/// ```
/// use riskcore::harm::{crash_harm, HarmModel, Party};
/// let ego = Party { position: [0.0, 0.0], yaw: 0.0, velocity: [10.0, 0.0], mass: 1500.0, protected: true };
/// let ped = Party { position: [2.0, 0.0], yaw: 0.0, velocity: [0.0, 0.0], mass: 75.0, protected: false };
/// let (h_ego, h_ped) = crash_harm(HarmModel::Lr4s, &ego, &ped);
/// assert!(h_ped > 0.35 && h_ego < 0.02);
/// ```
pub fn crash_harm(model: HarmModel, ego: &Party, other: &Party) -> (f64, f64) {
    let heading = |p: &Party| {
        let (s, c) = p.yaw.sin_cos();
        [c, s]
    };
    crash_harm_with_headings(model, ego, heading(ego), other, heading(other))
}

/// [`crash_harm`] with each party's heading (cos, sin) of its yaw already at hand (the scoring loop
/// has them): the impact areas come from [`Bearing::between`], with no trigonometry.
#[inline(always)]
pub fn crash_harm_with_headings(
    model: HarmModel,
    ego: &Party,
    ego_heading: [f64; 2],
    other: &Party,
    other_heading: [f64; 2],
) -> (f64, f64) {
    let (dv_ego, dv_other) = delta_v(ego.velocity, ego.mass, other.velocity, other.mass);
    (
        party_harm(model, ego, ego_heading, other, dv_ego),
        party_harm(model, other, other_heading, ego, dv_other),
    )
}

/// The harm of party `me` (heading (cos, sin) `heading`) with velocity change `dv` in a crash with
/// `them`. A function with `inline(always)`, not a closure: the closure was compiled out of line,
/// outside the AVX2 build of the scoring loop that calls it.
#[inline(always)]
fn party_harm(model: HarmModel, me: &Party, heading: [f64; 2], them: &Party, dv: f64) -> f64 {
    if !me.protected {
        model.unprotected_harm(dv)
    } else if !them.protected {
        model.protected_vs_unprotected_harm(dv)
    } else {
        model.protected_harm_at(dv, Bearing::between(me.position, heading, them.position))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lr4s_sample_values_of_the_reference() {
        // Reference table (risk-model-reference.md 2.3): dv 0/10/20/30 -> front/side/rear/pedestrian.
        // Each value is checked to half a unit of its last printed digit.
        let rows = [
            (0.0, ["0.0115", "0.0146", "0.0075", "0.0405"]),
            (10.0, ["0.064", "0.080", "0.042", "0.43"]),
            (20.0, ["0.286", "0.338", "0.206", "0.93"]),
            (30.0, ["0.70", "0.75", "0.60", "0.996"]),
        ];
        let m = HarmModel::Lr4s;
        for (dv, printed) in rows {
            let got = [
                m.protected_harm(dv, 0.0),
                m.protected_harm(dv, 1.5),
                m.protected_harm(dv, 3.0),
                m.unprotected_harm(dv),
            ];
            for (g, p) in got.iter().zip(printed) {
                let want: f64 = p.parse().unwrap();
                let tol = 0.5 * 10f64.powi(-(p.len() as i32 - 2));
                assert!((g - want).abs() <= tol, "dv {dv}: {g} vs {p}");
            }
            assert_eq!(m.protected_harm(dv, -1.5), m.protected_harm(dv, 1.5));
        }
    }

    #[test]
    fn area_boundaries_as_coded() {
        let r = |d: f64| d.to_radians();
        assert_eq!(Area4::of(r(44.9)), Area4::Front);
        assert_eq!(Area4::of(r(45.0)), Area4::LeftSide);
        assert_eq!(Area4::of(r(-45.0)), Area4::RightSide);
        assert_eq!(Area4::of(r(135.0)), Area4::Rear);
        assert_eq!(Area4::of(r(-135.0)), Area4::Rear);
        assert_eq!(Area4::of(r(-134.9)), Area4::RightSide);
        assert_eq!(Area12::of(r(0.0)).clock(), 12);
        assert_eq!(Area12::of(r(15.0)).clock(), 11);
        assert_eq!(Area12::of(r(-15.0)).clock(), 1);
        assert_eq!(Area12::of(r(90.0)).clock(), 9);
        assert_eq!(Area12::of(r(-90.0)).clock(), 3);
        assert_eq!(Area12::of(r(164.0)).clock(), 7);
        assert_eq!(Area12::of(r(-164.9)).clock(), 5);
        assert_eq!(Area12::of(r(-165.0)).clock(), 6);
        assert_eq!(Area12::of(r(180.0)).clock(), 6);
        assert_eq!(Area12::of(r(100.0)).symmetric(), 3);
        assert_eq!(Area12::of(r(-100.0)).symmetric(), 3);
    }

    #[test]
    fn areas_from_local_offsets_match_the_angle_rule() {
        // Every degree (the 45° lines exactly on their documented side), and offsets at all scales.
        for deg in -179i32..=180 {
            let a = (deg as f64).to_radians();
            for r in [1e-3, 1.0, 250.0] {
                let local = Bearing::Local([r * a.cos(), r * a.sin()]);
                if deg.abs() % 45 != 0 || deg.abs() == 90 || deg.abs() == 180 || deg == 0 {
                    assert_eq!(Area4::at(local), Area4::of(a), "{deg} deg");
                }
                assert_eq!(
                    Area12::at(local).clock(),
                    Area12::of(a).clock(),
                    "{deg} deg"
                );
            }
        }
        // The 45° boundaries as the reference codes them: 45 left, -45 right, ±135 rear.
        assert_eq!(Area4::at(Bearing::Local([1.0, 1.0])), Area4::LeftSide);
        assert_eq!(Area4::at(Bearing::Local([1.0, -1.0])), Area4::RightSide);
        assert_eq!(Area4::at(Bearing::Local([-1.0, 1.0])), Area4::Rear);
        assert_eq!(Area4::at(Bearing::Local([-1.0, -1.0])), Area4::Rear);
        assert_eq!(Area4::at(Bearing::Local([0.0, 0.0])), Area4::Front);
    }

    #[test]
    fn coincident_centres_take_the_angle_of_atan2_0_0() {
        // Regression: the offset (0, 0) was classified as the front whatever the own heading, while
        // the reference (and `impact_angle`) take atan2(0, 0) = 0, i.e. the angle -yaw.
        for k in 0..64 {
            let yaw = -3.1 + 0.1 * k as f64;
            let (s, c) = yaw.sin_cos();
            let local = Bearing::between([3.0, 4.0], [c, s], [3.0, 4.0]);
            let angle = impact_angle([3.0, 4.0], yaw, [3.0, 4.0]);
            if (angle.abs().to_degrees() - 45.0).abs() > 1e-9
                && (angle.abs().to_degrees() - 135.0).abs() > 1e-9
            {
                assert_eq!(Area4::at(local), Area4::of(angle), "yaw {yaw}");
            }
        }
    }

    #[test]
    fn crash_harm_with_headings_equals_crash_harm() {
        for k in 0..200 {
            let f = k as f64;
            let ego = Party {
                position: [0.3 * f, -0.2 * f],
                yaw: 0.37 * f,
                velocity: [8.0 * (0.1 * f).cos(), 3.0],
                mass: 1500.0,
                protected: true,
            };
            let other = Party {
                position: [5.0 * (0.7 * f).sin(), 4.0 * (0.3 * f).cos()],
                yaw: -0.21 * f,
                velocity: [-4.0, 6.0 * (0.05 * f).sin()],
                mass: 1200.0 + f,
                protected: k % 5 != 0,
            };
            for model in &HarmModel::ALL {
                let (s1, c1) = ego.yaw.sin_cos();
                let (s2, c2) = other.yaw.sin_cos();
                let a = crash_harm(*model, &ego, &other);
                let b = crash_harm_with_headings(*model, &ego, [c1, s1], &other, [c2, s2]);
                assert_eq!(a, b, "{model:?} case {k}");
            }
        }
    }

    #[test]
    fn wrap_is_half_open() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-15);
        // The fast path is fmod's own result.
        for i in 0..100_000 {
            let a = -20.0 + 40.0 * i as f64 / 100_000.0;
            let mut w = a % (2.0 * PI);
            if w > PI {
                w -= 2.0 * PI;
            } else if w <= -PI {
                w += 2.0 * PI;
            }
            assert_eq!(wrap_angle(a).to_bits(), w.to_bits(), "{a}");
        }
    }

    #[test]
    fn hand_computed_values_of_every_table() {
        let s = sigmoid;
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-15, "{a} vs {b}");
        close(
            HarmModel::Lr4a.protected_harm(10.0, 1.0),
            s(-4.476 + 1.79 + 0.250),
        );
        close(
            HarmModel::Lr4a.protected_harm(10.0, -1.0),
            s(-4.476 + 1.79 + 0.259),
        );
        close(HarmModel::Lr1s.protected_harm(10.0, 3.0), s(-4.591 + 1.85));
        close(
            HarmModel::Lr12s.protected_harm(10.0, (-100f64).to_radians()),
            s(-4.620 + 1.89 + 0.470),
        );
        close(
            HarmModel::Lr12a.protected_harm(10.0, (-100f64).to_radians()),
            s(-4.626 + 1.89 + 0.459),
        );
        close(
            HarmModel::Lr12a.protected_harm(10.0, (100f64).to_radians()),
            s(-4.626 + 1.89 + 0.482),
        );
        close(HarmModel::Lr12a.protected_harm(10.0, 0.0), s(-4.626 + 1.89));
        close(
            HarmModel::RefSpeedIgnoreAngle.protected_harm(20.0, 0.0),
            (20.0f64 / 51.144).powf(1.570),
        );
        close(
            HarmModel::RefSpeedReducedSym.protected_harm(20.0, 1.0),
            (20.0f64 / 46.774).powf(1.531),
        );
        close(
            HarmModel::RefSpeedReducedSym.protected_harm(20.0, 3.0),
            (20.0f64 / 66.956).powf(1.531),
        );
        close(HarmModel::RefSpeedReducedSym.protected_harm(70.0, 3.0), 1.0);
        close(HarmModel::Gidas.protected_harm(10.0, 1.0), s(-5.820 + 2.92));
        close(
            HarmModel::Gidas.unprotected_harm(10.0),
            1.0 / (1.0 + (1.786f64 - 2.59).exp()),
        );
        close(boundary_harm(20.0), s(-4.591 + 0.185 * 20.0));
    }

    #[test]
    fn names_round_trip() {
        for m in HarmModel::ALL {
            assert_eq!(HarmModel::from_name(m.name(), "harm_model").unwrap(), m);
        }
        assert!(matches!(
            HarmModel::from_name("lr5", "harm_model"),
            Err(RiskError::UnknownName { .. })
        ));
    }
}
