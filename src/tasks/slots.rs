//! An object's slots as the answers write them (class, centre, size, yaw).

use std::collections::BTreeMap;

use super::format;
use super::target::ObjectTarget;

/// The slots of an object description: class, x, y, length, width, height, yaw.
pub fn object_slots(o: &ObjectTarget, slots: &mut BTreeMap<&'static str, String>) {
    box_slots(o.class, o.center, o.size_lwh, o.yaw_deg, slots);
}

/// The slots of an object's class and 3D box, as the answers write them.
pub fn box_slots(
    class: crate::scene::DetectionClass,
    center: [f64; 3],
    size_lwh: [f64; 3],
    yaw_deg: f64,
    slots: &mut BTreeMap<&'static str, String>,
) {
    slots.insert("class", class.name().to_string());
    slots.insert("x", format::signed(center[0]));
    slots.insert("y", format::signed(center[1]));
    slots.insert("length", format::unsigned(size_lwh[0]));
    slots.insert("width", format::unsigned(size_lwh[1]));
    slots.insert("height", format::unsigned(size_lwh[2]));
    slots.insert("yaw", format::signed(yaw_deg));
}

/// The slots of an SP-02 style answer.
pub const OBJECT_SLOTS: [&str; 7] = ["class", "x", "y", "length", "width", "height", "yaw"];
