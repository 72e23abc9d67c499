//! Closed sets of the scene model: detection classes and visibility levels.

use serde::{Deserialize, Serialize};

/// The 10 nuScenes detection classes, the only objects answers name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectionClass {
    /// `car` (nuScenes `vehicle.car`).
    Car,
    /// `truck` (nuScenes `vehicle.truck`).
    Truck,
    /// `bus` (nuScenes `vehicle.bus.bendy` and `vehicle.bus.rigid`).
    Bus,
    /// `trailer` (nuScenes `vehicle.trailer`).
    Trailer,
    /// `construction_vehicle` (nuScenes `vehicle.construction`).
    ConstructionVehicle,
    /// `pedestrian`: adults, children, construction workers, police officers.
    Pedestrian,
    /// `motorcycle` (nuScenes `vehicle.motorcycle`).
    Motorcycle,
    /// `bicycle` (nuScenes `vehicle.bicycle`).
    Bicycle,
    /// `traffic_cone` (nuScenes `movable_object.trafficcone`).
    TrafficCone,
    /// `barrier` (nuScenes `movable_object.barrier`).
    Barrier,
}

impl DetectionClass {
    /// All ten, in nuScenes' detection order.
    pub const ALL: [DetectionClass; 10] = [
        DetectionClass::Car,
        DetectionClass::Truck,
        DetectionClass::Bus,
        DetectionClass::Trailer,
        DetectionClass::ConstructionVehicle,
        DetectionClass::Pedestrian,
        DetectionClass::Motorcycle,
        DetectionClass::Bicycle,
        DetectionClass::TrafficCone,
        DetectionClass::Barrier,
    ];

    /// The detection name, e.g. `traffic_cone` (also its serialized form).
    pub fn name(self) -> &'static str {
        match self {
            DetectionClass::Car => "car",
            DetectionClass::Truck => "truck",
            DetectionClass::Bus => "bus",
            DetectionClass::Trailer => "trailer",
            DetectionClass::ConstructionVehicle => "construction_vehicle",
            DetectionClass::Pedestrian => "pedestrian",
            DetectionClass::Motorcycle => "motorcycle",
            DetectionClass::Bicycle => "bicycle",
            DetectionClass::TrafficCone => "traffic_cone",
            DetectionClass::Barrier => "barrier",
        }
    }

    /// The class with this detection name, or `None`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The standard mapping from nuScenes general categories (as in
    /// nuscenes-devkit's `category_to_detection_name`). Lyft's flat names
    /// (`car`, `truck`, ...) map to themselves where they are classes
    /// (`other_vehicle`, `animal`, `emergency_vehicle` are not targets).
    pub fn from_category(category: &str) -> Option<Self> {
        use DetectionClass::*;
        Some(match category {
            "vehicle.car" => Car,
            "vehicle.truck" => Truck,
            "vehicle.bus.bendy" | "vehicle.bus.rigid" => Bus,
            "vehicle.trailer" => Trailer,
            "vehicle.construction" => ConstructionVehicle,
            "human.pedestrian.adult"
            | "human.pedestrian.child"
            | "human.pedestrian.construction_worker"
            | "human.pedestrian.police_officer" => Pedestrian,
            "vehicle.motorcycle" => Motorcycle,
            "vehicle.bicycle" => Bicycle,
            "movable_object.trafficcone" => TrafficCone,
            "movable_object.barrier" => Barrier,
            flat => return Self::from_name(flat),
        })
    }
}

/// nuScenes visibility levels: the fraction of the object visible in all six images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Visibility {
    /// Token "1": 0-40 %.
    V0To40 = 1,
    /// Token "2": 40-60 %.
    V40To60 = 2,
    /// Token "3": 60-80 %.
    V60To80 = 3,
    /// Token "4": 80-100 %.
    V80To100 = 4,
}

impl Visibility {
    /// The visibility of a level 1 to 4 (the nuScenes visibility token), or `None`.
    pub fn from_level(level: u8) -> Option<Self> {
        Some(match level {
            1 => Visibility::V0To40,
            2 => Visibility::V40To60,
            3 => Visibility::V60To80,
            4 => Visibility::V80To100,
            _ => return None,
        })
    }
    /// The level, 1 to 4 (the nuScenes visibility token).
    pub fn level(self) -> u8 {
        self as u8
    }
}
