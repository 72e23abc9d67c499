//! The one map from stable task ids to implementations.

use super::{Task, TaskId};

static SP01: super::sp01_drivable::Sp01 = super::sp01_drivable::Sp01;
static SP02: super::sp02_box_query::Sp02 = super::sp02_box_query::Sp02;
static SP03: super::sp03_arrow::Sp03 = super::sp03_arrow::Sp03;
static SP04: super::sp04_mask::Sp04 = super::sp04_mask::Sp04;
static SR01: super::sr01_lane_objects::Sr01 = super::sr01_lane_objects::Sr01;
static SR02: super::sr02_nearest_in_sector::Sr02 = super::sr02_nearest_in_sector::Sr02;
static SR03: super::sr03_distance::Sr03 = super::sr03_distance::Sr03;
static SR04: super::sr04_future_position::Sr04 = super::sr04_future_position::Sr04;

/// All tasks, in id order.
pub fn registry() -> [&'static dyn Task; 8] {
    [&SP01, &SP02, &SP03, &SP04, &SR01, &SR02, &SR03, &SR04]
}

pub fn task(id: TaskId) -> &'static dyn Task {
    match id {
        TaskId::Sp01 => &SP01,
        TaskId::Sp02 => &SP02,
        TaskId::Sp03 => &SP03,
        TaskId::Sp04 => &SP04,
        TaskId::Sr01 => &SR01,
        TaskId::Sr02 => &SR02,
        TaskId::Sr03 => &SR03,
        TaskId::Sr04 => &SR04,
    }
}
