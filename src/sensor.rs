//! Rangefinders' own limits: the range each datasheet gives and the values some print for
//! "no reading" (sentinels). A rig file's `sensor = "TFMini"` makes samples outside the range
//! invalid as `below min_range` / `above max_range` and a sentinel invalid with a reason of
//! its own ([`crate::Invalid::Sentinel`]), so that a TFMini's 65535 is not a point 655 m away
//! and its 30 cm floor not a sphere around the scanner.

use serde::{Deserialize, Serialize};

use crate::rig::DistanceUnit;

/// A rangefinder or 2D lidar whose limits pantilt knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(try_from = "String", into = "String")]
pub enum Sensor {
    /// Benewake TFMini: 0.3–12 m; 65535 cm for no signal, 30 cm for anything nearer.
    TfMini,
    /// Benewake TFMini Plus and TFMini-S: 0.1–12 m; 65535 cm (no signal) and 65534 cm
    /// (saturated), the 16-bit forms of their −1 and −2.
    TfMiniPlus,
    /// Benewake TF-Luna: 0.2–8 m (an unreliable reading is 0, no return).
    TfLuna,
    /// Benewake TF02: 0.4–22 m.
    Tf02,
    /// Garmin LIDAR-Lite v3: 0.05–40 m; 1 cm for no return.
    LidarLiteV3,
    /// Garmin LIDAR-Lite v4 LED: 0.05–10 m.
    LidarLiteV4,
    /// ST VL53L0X: 0.03–2 m; 8190 and 8191 mm out of range (the common Arduino libraries).
    Vl53l0x,
    /// ST VL53L1X: 0.04–4 m.
    Vl53l1x,
    /// YDLidar X2: 0.12–8 m (0 for no return).
    YdlidarX2,
    /// YDLidar X4: 0.12–10 m (0 for no return).
    YdlidarX4,
    /// Slamtec RPLidar A1: 0.15–12 m (0 for no return).
    RplidarA1,
    /// Slamtec RPLidar A2: 0.15–12 m (0 for no return).
    RplidarA2,
    /// Hokuyo URG-04LX: 0.02–5.6 m (values below 20 mm are error codes).
    HokuyoUrg04lx,
}

/// A value a sensor prints instead of a distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sentinel {
    /// The value as the sensor prints it, in [`Sentinel::unit`].
    pub value: f64,
    /// The unit the sensor prints distances in.
    pub unit: DistanceUnit,
    /// What it means ("no signal").
    pub means: &'static str,
}

/// The most sentinels a sensor has (the kernels test this many values).
pub const MAX_SENTINELS: usize = 2;

impl Sentinel {
    /// The raw distance a log in `unit` holds for it (the f32 a reader parses it to).
    pub fn raw(&self, unit: DistanceUnit) -> f32 {
        (self.value * self.unit.to_m() / unit.to_m()) as f32
    }
}

const fn cm(value: f64, means: &'static str) -> Sentinel {
    Sentinel {
        value,
        unit: DistanceUnit::Cm,
        means,
    }
}

const fn mm(value: f64, means: &'static str) -> Sentinel {
    Sentinel {
        value,
        unit: DistanceUnit::Mm,
        means,
    }
}

impl Sensor {
    /// Every sensor pantilt knows, in the order the messages list them.
    pub const ALL: [Sensor; 13] = [
        Sensor::TfMini,
        Sensor::TfMiniPlus,
        Sensor::TfLuna,
        Sensor::Tf02,
        Sensor::LidarLiteV3,
        Sensor::LidarLiteV4,
        Sensor::Vl53l0x,
        Sensor::Vl53l1x,
        Sensor::YdlidarX2,
        Sensor::YdlidarX4,
        Sensor::RplidarA1,
        Sensor::RplidarA2,
        Sensor::HokuyoUrg04lx,
    ];

    /// The name rig files use (any case, spaces, dashes and underscores aside).
    pub fn name(self) -> &'static str {
        match self {
            Sensor::TfMini => "TFMini",
            Sensor::TfMiniPlus => "TFMini Plus",
            Sensor::TfLuna => "TF-Luna",
            Sensor::Tf02 => "TF02",
            Sensor::LidarLiteV3 => "LIDAR-Lite v3",
            Sensor::LidarLiteV4 => "LIDAR-Lite v4",
            Sensor::Vl53l0x => "VL53L0X",
            Sensor::Vl53l1x => "VL53L1X",
            Sensor::YdlidarX2 => "YDLidar X2",
            Sensor::YdlidarX4 => "YDLidar X4",
            Sensor::RplidarA1 => "RPLidar A1",
            Sensor::RplidarA2 => "RPLidar A2",
            Sensor::HokuyoUrg04lx => "Hokuyo URG-04LX",
        }
    }

    /// The least and greatest distance the datasheet gives, metres.
    pub fn range(self) -> (f64, f64) {
        match self {
            Sensor::TfMini => (0.3, 12.0),
            Sensor::TfMiniPlus => (0.1, 12.0),
            Sensor::TfLuna => (0.2, 8.0),
            Sensor::Tf02 => (0.4, 22.0),
            Sensor::LidarLiteV3 => (0.05, 40.0),
            Sensor::LidarLiteV4 => (0.05, 10.0),
            Sensor::Vl53l0x => (0.03, 2.0),
            Sensor::Vl53l1x => (0.04, 4.0),
            Sensor::YdlidarX2 => (0.12, 8.0),
            Sensor::YdlidarX4 => (0.12, 10.0),
            Sensor::RplidarA1 => (0.15, 12.0),
            Sensor::RplidarA2 => (0.15, 12.0),
            Sensor::HokuyoUrg04lx => (0.02, 5.6),
        }
    }

    /// The values it prints instead of a distance (zero and negative values need none: they
    /// are no return for every sensor).
    pub fn sentinels(self) -> &'static [Sentinel] {
        const TFMINI: [Sentinel; 2] = [
            cm(65535.0, "no signal"),
            cm(30.0, "too near: the sensor's floor"),
        ];
        const TFMINI_PLUS: [Sentinel; 2] =
            [cm(65535.0, "no signal"), cm(65534.0, "signal saturated")];
        const LIDAR_LITE: [Sentinel; 1] = [cm(1.0, "no return")];
        const VL53L0X: [Sentinel; 2] = [mm(8190.0, "out of range"), mm(8191.0, "out of range")];
        match self {
            Sensor::TfMini => &TFMINI,
            Sensor::TfMiniPlus => &TFMINI_PLUS,
            Sensor::LidarLiteV3 => &LIDAR_LITE,
            Sensor::Vl53l0x => &VL53L0X,
            _ => &[],
        }
    }

    /// The sensor a rig file names, in any case, spaces, dashes and underscores aside
    /// (`tfmini`, `TFMini-S`, `lidar_lite_v3`).
    pub fn from_name(name: &str) -> Option<Sensor> {
        let key = squeeze(name);
        let alias = match key.as_str() {
            "tfminis" => Some(Sensor::TfMiniPlus),
            "lidarlite" => Some(Sensor::LidarLiteV3),
            "urg04lx" => Some(Sensor::HokuyoUrg04lx),
            _ => None,
        };
        alias.or_else(|| Sensor::ALL.into_iter().find(|s| squeeze(s.name()) == key))
    }

    /// The sensors that print `raw` (a raw distance in `unit`) for no reading, with what it
    /// means for each.
    pub fn printing(raw: f32, unit: DistanceUnit) -> Vec<(Sensor, &'static str)> {
        let mut found = Vec::new();
        for s in Sensor::ALL {
            for t in s.sentinels() {
                if t.raw(unit) == raw {
                    found.push((s, t.means));
                }
            }
        }
        found
    }

    /// Every sensor's name, for messages.
    pub fn names() -> String {
        Sensor::ALL.map(|s| s.name()).join(", ")
    }
}

fn squeeze(name: &str) -> String {
    name.chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .map(|c| c.to_ascii_lowercase())
        .collect()
}

impl std::fmt::Display for Sensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl TryFrom<String> for Sensor {
    type Error = String;
    fn try_from(s: String) -> std::result::Result<Sensor, String> {
        Sensor::from_name(&s).ok_or_else(|| {
            format!(
                "'{s}' is not a sensor pantilt knows ({}); leave `sensor` out and set \
                 min_range and max_range instead",
                Sensor::names()
            )
        })
    }
}

impl From<Sensor> for String {
    fn from(s: Sensor) -> String {
        s.name().to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_reads_back_as_its_sensor() {
        for s in Sensor::ALL {
            assert_eq!(Sensor::from_name(s.name()), Some(s));
            assert_eq!(Sensor::from_name(&s.name().to_uppercase()), Some(s));
            let (lo, hi) = s.range();
            assert!(0.0 < lo && lo < hi, "{s}");
            assert!(s.sentinels().len() <= MAX_SENTINELS, "{s}");
        }
        assert_eq!(Sensor::from_name("tfmini-s"), Some(Sensor::TfMiniPlus));
        assert_eq!(
            Sensor::from_name("lidar_lite_v3"),
            Some(Sensor::LidarLiteV3)
        );
        assert_eq!(Sensor::from_name("TFMini  Plus"), Some(Sensor::TfMiniPlus));
        assert_eq!(Sensor::from_name("sonar"), None);
    }

    #[test]
    fn an_unknown_sensor_lists_the_known_ones() {
        let e = Sensor::try_from("HC-SR04".to_owned()).unwrap_err();
        assert!(
            e.contains("'HC-SR04'") && e.contains("TFMini, TFMini Plus"),
            "{e}"
        );
    }
}
