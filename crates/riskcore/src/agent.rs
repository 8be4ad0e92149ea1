//! Road-user types, their masses and their protection class (spec section 3).
//!
//! Entry points: [`AgentType`] (by name with [`AgentType::from_name`], by the project's integer code
//! with [`AgentType::from_code`]), [`AgentType::mass`] and [`AgentType::is_protected`], and the
//! mass rule as data ([`FIXED_MASS_KG`], [`VEHICLE_MASS_REGRESSION`], [`MIN_VEHICLE_MASS_KG`]).

use crate::error::RiskError;

/// The road-user types the core knows. The order is the stable integer coding used across the
/// project (`irpred.AGENT_TYPES` is read from [`AgentType::NAMES`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum AgentType {
    /// Passenger car.
    Car = 0,
    /// Van.
    Van = 1,
    /// Truck (25 t).
    Truck = 2,
    /// Bus (13 t).
    Bus = 3,
    /// Motorcycle (250 kg, unprotected).
    Motorcycle = 4,
    /// Cyclist (90 kg, unprotected).
    Cyclist = 5,
    /// Pedestrian (75 kg, unprotected).
    Pedestrian = 6,
    /// Unknown vehicle: mass from the car regression, protected.
    Unknown = 7,
}

impl AgentType {
    /// Every type, in coding order.
    pub const ALL: [AgentType; 8] = [
        AgentType::Car,
        AgentType::Van,
        AgentType::Truck,
        AgentType::Bus,
        AgentType::Motorcycle,
        AgentType::Cyclist,
        AgentType::Pedestrian,
        AgentType::Unknown,
    ];
    /// The names, in coding order; the one source of truth for the Python side too.
    pub const NAMES: [&'static str; 8] = [
        "car",
        "van",
        "truck",
        "bus",
        "motorcycle",
        "cyclist",
        "pedestrian",
        "unknown",
    ];

    /// The type's name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// Parse a name (exact, lower case).
    pub fn from_name(name: &str, arg: &'static str, index: Vec<usize>) -> Result<Self, RiskError> {
        Self::NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| Self::ALL[i])
            .ok_or_else(|| RiskError::UnknownName {
                arg,
                index,
                got: name.to_string(),
                allowed: Self::NAMES.to_vec(),
            })
    }

    /// From the integer coding.
    pub fn from_code(code: i64, arg: &'static str, index: Vec<usize>) -> Result<Self, RiskError> {
        if (0..Self::ALL.len() as i64).contains(&code) {
            Ok(Self::ALL[code as usize])
        } else {
            Err(RiskError::OutOfRange {
                arg,
                index,
                rule: format!(
                    "agent type code must be in 0..{} (got {code})",
                    Self::ALL.len()
                ),
            })
        }
    }

    /// Protected road users (car, van, truck, bus, unknown vehicle) get the vehicle harm models;
    /// unprotected ones (motorcycle, cyclist, pedestrian) the vulnerable-road-user model.
    pub fn is_protected(self) -> bool {
        !matches!(
            self,
            AgentType::Motorcycle | AgentType::Cyclist | AgentType::Pedestrian
        )
    }

    /// Mass in kg from the type rule of the spec; car, van and unknown from the **true** size:
    /// m = -1333.5 + 526.9 (l w)^0.8.
    ///
    /// # Example
    /// ```
    /// use riskcore::AgentType;
    /// let car = AgentType::from_name("car", "agent_types", vec![0]).unwrap();
    /// assert!((car.mass(4.5, 1.8) - (-1333.5 + 526.9 * (4.5f64 * 1.8).powf(0.8))).abs() < 1e-9);
    /// assert_eq!(AgentType::Pedestrian.mass(0.5, 0.5), 75.0);
    /// assert!(!AgentType::Cyclist.is_protected());
    /// let err = AgentType::from_name("lorry", "agent_types", vec![2]).unwrap_err();
    /// assert!(err.to_string().starts_with("agent_types[2]: unknown name \"lorry\""));
    /// ```
    pub fn mass(self, length: f64, width: f64) -> f64 {
        match self.fixed_mass() {
            Some(m) => m,
            None => {
                // Regression of the reference (Geisslinger et al.); clamp so tiny boxes keep a positive mass.
                let [a, b, e] = VEHICLE_MASS_REGRESSION;
                (a + b * (length * width).powf(e)).max(MIN_VEHICLE_MASS_KG)
            }
        }
    }

    /// The type's fixed mass in kg, `None` for the types whose mass comes from their size.
    pub fn fixed_mass(self) -> Option<f64> {
        FIXED_MASS_KG
            .iter()
            .find(|(t, _)| *t == self)
            .map(|(_, m)| *m)
    }
}

/// The fixed masses (kg) of the spec's type rule, as data (the binding exports it; one source).
pub const FIXED_MASS_KG: [(AgentType, f64); 5] = [
    (AgentType::Truck, 25_000.0),
    (AgentType::Bus, 13_000.0),
    (AgentType::Motorcycle, 250.0),
    (AgentType::Cyclist, 90.0),
    (AgentType::Pedestrian, 75.0),
];

/// The vehicle mass regression m = a + b (l w)^e (car, van, unknown), [a, b, e].
pub const VEHICLE_MASS_REGRESSION: [f64; 3] = [-1333.5, 526.9, 0.8];

/// The regression goes negative below about 2.3 m^2 of footprint; a vehicle never weighs less than this.
pub const MIN_VEHICLE_MASS_KG: f64 = 100.0;
