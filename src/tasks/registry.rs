//! The one list of the tasks: each line gives a task's stable code, its
//! [`TaskId`] variant and its implementation, and drives the enum (with its
//! serde name), [`TaskId::ALL`], [`TaskId::code`], the registry, [`task`] and
//! the bundled `templates/<CODE>.json` list. Adding a task is its file and
//! one line here.

use super::Task;

macro_rules! tasks {
    ($($(#[$meta:meta])* $code:literal => $variant:ident, $module:ident :: $ty:ident;)*) => {
        /// The stable task ids.
        #[derive(
            Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash,
            serde::Serialize, serde::Deserialize,
        )]
        pub enum TaskId {
            $($(#[$meta])* #[serde(rename = $code)] $variant,)*
        }

        impl TaskId {
            /// Every task, in id order.
            pub const ALL: [TaskId; [$($code),*].len()] = [$(TaskId::$variant),*];

            /// The stable code, e.g. `SP-01`.
            pub fn code(self) -> &'static str {
                match self {
                    $(TaskId::$variant => $code,)*
                }
            }
        }

        /// All tasks, in id order.
        pub fn registry() -> [&'static dyn Task; TaskId::ALL.len()] {
            [$(&super::$module::$ty),*]
        }

        /// The implementation of task `id`.
        pub fn task(id: TaskId) -> &'static dyn Task {
            match id {
                $(TaskId::$variant => &super::$module::$ty,)*
            }
        }

        /// The templates shipped in `templates/`, compiled in: (file name, text).
        pub(super) const BUNDLED: [(&str, &str); TaskId::ALL.len()] = [
            $((concat!($code, ".json"), include_str!(concat!("../../templates/", $code, ".json"))),)*
        ];
    };
}

tasks! {
    /// SP-01: is a point ahead of the ego in a drivable area?
    "SP-01" => Sp01, sp01_drivable::Sp01;
    /// SP-02: identify the object in a camera's 2D box and describe it in 3D.
    "SP-02" => Sp02, sp02_box_query::Sp02;
    /// SP-03: identify the object an arrow points at and describe it in 3D.
    "SP-03" => Sp03, sp03_arrow::Sp03;
    /// SP-04: identify the object in a masked region (answerable from LiDAR).
    "SP-04" => Sp04, sp04_mask::Sp04;
    /// SR-01: the objects on a lane given by three points.
    "SR-01" => Sr01, sr01_lane_objects::Sr01;
    /// SR-02: the nearest object in a sector around the ego.
    "SR-02" => Sr02, sr02_nearest_in_sector::Sr02;
    /// SR-03: the distance between two indicated objects.
    "SR-03" => Sr03, sr03_distance::Sr03;
    /// SR-04: an object's position T seconds later, in the current ego frame.
    "SR-04" => Sr04, sr04_future_position::Sr04;
}
