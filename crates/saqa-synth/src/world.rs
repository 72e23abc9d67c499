//! The example world: roads of constant curvature, actors moving along them,
//! the ego's trajectory, and the sensor rig. Pure functions of time.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use saqa::geometry::Box3;
use saqa::scene::CameraChannel;

/// Width of one travel lane, metres.
pub const LANE_WIDTH_M: f64 = 3.5;
/// Shoulder beyond the outer lane edge (drivable), then the sidewalk.
pub const SHOULDER_M: f64 = 2.0;
/// Width of the sidewalk beyond the shoulder, metres.
pub const SIDEWALK_M: f64 = 3.0;

/// A road of constant curvature: s along it, d to its left.
#[derive(Debug, Clone, Copy)]
pub struct Road {
    /// Global (x, y) of the centreline at s = 0, metres.
    pub origin: [f64; 2],
    /// Heading of the centreline at s = 0, radians counter-clockwise from global +x.
    pub heading0_rad: f64,
    /// 1/m, positive turns left; 0 is straight.
    pub curvature: f64,
    /// Length of the road along s, metres.
    pub length_m: f64,
    /// Travel lanes in each direction.
    pub lanes_per_direction: u32,
}

impl Road {
    /// Lane centres, metres left of the centreline, right to left. Negative
    /// lanes drive along +s (the ego's direction), positive ones against it.
    pub fn lane_offsets(&self) -> Vec<f64> {
        let n = self.lanes_per_direction as i32;
        (-n..n)
            .map(|i| (f64::from(i) + 0.5) * LANE_WIDTH_M)
            .collect()
    }

    /// Outer edge of the travel lanes.
    pub fn lanes_half_width(&self) -> f64 {
        f64::from(self.lanes_per_direction) * LANE_WIDTH_M
    }

    /// Edge of the drivable surface (lanes and shoulders).
    pub fn road_half_width(&self) -> f64 {
        self.lanes_half_width() + SHOULDER_M
    }

    /// Outer edge of the sidewalk.
    pub fn sidewalk_outer(&self) -> f64 {
        self.road_half_width() + SIDEWALK_M
    }

    /// Heading of the centreline at arc length `s` (metres), radians, not wrapped.
    pub fn heading(&self, s: f64) -> f64 {
        self.heading0_rad + self.curvature * s
    }

    /// Global (x, y) of the point at arc length `s`, offset `d` to the left.
    pub fn point(&self, s: f64, d: f64) -> [f64; 2] {
        let h = self.heading(s);
        let (c, n) = if self.curvature.abs() < 1e-12 {
            let c = [
                self.origin[0] + s * self.heading0_rad.cos(),
                self.origin[1] + s * self.heading0_rad.sin(),
            ];
            (c, [-h.sin(), h.cos()])
        } else {
            let k = self.curvature;
            let h0 = self.heading0_rad;
            let c = [
                self.origin[0] + (h.sin() - h0.sin()) / k,
                self.origin[1] - (h.cos() - h0.cos()) / k,
            ];
            (c, [-h.sin(), h.cos()])
        };
        [c[0] + d * n[0], c[1] + d * n[1]]
    }

    /// (s, d) of a global point; exact inverse of [`Road::point`].
    pub fn to_sd(&self, x: f64, y: f64) -> (f64, f64) {
        let h0 = self.heading0_rad;
        let n0 = [-h0.sin(), h0.cos()];
        if self.curvature.abs() < 1e-12 {
            let (dx, dy) = (x - self.origin[0], y - self.origin[1]);
            return (dx * h0.cos() + dy * h0.sin(), dx * n0[0] + dy * n0[1]);
        }
        let k = self.curvature;
        let centre = [self.origin[0] + n0[0] / k, self.origin[1] + n0[1] / k];
        let (rx, ry) = (x - centre[0], y - centre[1]);
        let r = (rx * rx + ry * ry).sqrt();
        let d = 1.0 / k - k.signum() * r;
        // The left normal n(s) points from the centre to the point for k < 0, away for k > 0.
        let (nx, ny) = if k > 0.0 { (-rx, -ry) } else { (rx, ry) };
        let h = (-nx).atan2(ny);
        let mut dh = h - h0;
        // Unwrap towards the road's own range of headings.
        let mid = 0.5 * k * self.length_m;
        while dh - mid > PI {
            dh -= 2.0 * PI;
        }
        while dh - mid < -PI {
            dh += 2.0 * PI;
        }
        (dh / k, d)
    }
}

/// What kind of thing an actor is: its category, size and colour.
#[derive(Debug, Clone, Copy)]
pub struct Kind {
    /// The nuScenes category name, e.g. `vehicle.car`.
    pub category: &'static str,
    /// Width, length, height, metres (nuScenes order).
    pub size_wlh: [f64; 3],
    /// Colour in the rendered camera images.
    pub rgb: [u8; 3],
    /// Lidar return intensity.
    pub intensity: f32,
}

/// A red car.
pub const CAR: Kind = Kind {
    category: "vehicle.car",
    size_wlh: [1.9, 4.6, 1.6],
    rgb: [170, 40, 45],
    intensity: 35.0,
};
/// A blue car.
pub const CAR_BLUE: Kind = Kind {
    category: "vehicle.car",
    size_wlh: [1.8, 4.3, 1.5],
    rgb: [40, 70, 160],
    intensity: 30.0,
};
/// A white car.
pub const CAR_WHITE: Kind = Kind {
    category: "vehicle.car",
    size_wlh: [1.95, 4.8, 1.7],
    rgb: [215, 215, 210],
    intensity: 60.0,
};
/// A yellow truck.
pub const TRUCK: Kind = Kind {
    category: "vehicle.truck",
    size_wlh: [2.5, 7.5, 3.2],
    rgb: [230, 200, 60],
    intensity: 45.0,
};
/// A green rigid bus.
pub const BUS: Kind = Kind {
    category: "vehicle.bus.rigid",
    size_wlh: [2.9, 11.5, 3.4],
    rgb: [60, 150, 90],
    intensity: 50.0,
};
/// A grey trailer.
pub const TRAILER: Kind = Kind {
    category: "vehicle.trailer",
    size_wlh: [2.5, 9.0, 3.6],
    rgb: [140, 140, 150],
    intensity: 40.0,
};
/// An orange construction vehicle.
pub const CONSTRUCTION: Kind = Kind {
    category: "vehicle.construction",
    size_wlh: [2.6, 6.0, 3.0],
    rgb: [240, 150, 20],
    intensity: 45.0,
};
/// A black motorcycle.
pub const MOTORCYCLE: Kind = Kind {
    category: "vehicle.motorcycle",
    size_wlh: [0.8, 2.1, 1.5],
    rgb: [30, 30, 30],
    intensity: 20.0,
};
/// A blue bicycle.
pub const BICYCLE: Kind = Kind {
    category: "vehicle.bicycle",
    size_wlh: [0.6, 1.8, 1.4],
    rgb: [20, 120, 200],
    intensity: 20.0,
};
/// An adult pedestrian, in purple.
pub const ADULT: Kind = Kind {
    category: "human.pedestrian.adult",
    size_wlh: [0.7, 0.75, 1.75],
    rgb: [120, 60, 140],
    intensity: 15.0,
};
/// A child pedestrian, in pink.
pub const CHILD: Kind = Kind {
    category: "human.pedestrian.child",
    size_wlh: [0.5, 0.5, 1.2],
    rgb: [200, 90, 160],
    intensity: 15.0,
};
/// An orange traffic cone.
pub const CONE: Kind = Kind {
    category: "movable_object.trafficcone",
    size_wlh: [0.4, 0.4, 0.75],
    rgb: [250, 110, 20],
    intensity: 80.0,
};
/// A white barrier, 2.2 m wide.
pub const BARRIER: Kind = Kind {
    category: "movable_object.barrier",
    size_wlh: [2.2, 0.5, 1.0],
    rgb: [235, 235, 235],
    intensity: 90.0,
};
/// A cart (`movable_object.pushable_pullable`): not a detection class.
pub const CART: Kind = Kind {
    category: "movable_object.pushable_pullable",
    size_wlh: [0.8, 1.1, 1.1],
    rgb: [110, 80, 50],
    intensity: 25.0,
};

/// One thing in the world, moving along its road at constant speed.
#[derive(Debug, Clone, Copy)]
pub struct Actor {
    /// What the actor is.
    pub kind: Kind,
    /// Position along the road at t = 0 (the scene's first keyframe), metres.
    pub s0_m: f64,
    /// Offset to the left of the road centreline, metres (constant).
    pub d_m: f64,
    /// Speed along +s, m/s (negative for oncoming traffic).
    pub speed_mps: f64,
    /// Heading relative to the road direction of travel (0 along +s).
    pub heading_offset_rad: f64,
}

impl Actor {
    /// Whether it moves (speed above 0.05 m/s), which sets its nuScenes attribute.
    pub fn moving(&self) -> bool {
        self.speed_mps.abs() > 0.05
    }

    /// The actor's box in the global frame at time `t_s` after the scene start.
    pub fn box_at(&self, road: &Road, t_s: f64) -> Box3 {
        let s = self.s0_m + self.speed_mps * t_s;
        let [x, y] = road.point(s, self.d_m);
        let base = if self.speed_mps < 0.0 { PI } else { 0.0 };
        let yaw = wrap(road.heading(s) + base + self.heading_offset_rad);
        let [w, l, h] = self.kind.size_wlh;
        Box3 {
            center: Point3::new(x, y, h / 2.0),
            size_lwh: [l, w, h],
            rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        }
    }
}

/// An angle wrapped into (-pi, pi], radians.
pub fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// One scene of the example world.
#[derive(Debug, Clone)]
pub struct SceneSpec {
    /// The nuScenes scene name, e.g. `synth-0001`.
    pub name: String,
    /// The scene's description (nuScenes `scene.description`).
    pub description: String,
    /// The split it belongs to: `train` or `val`.
    pub split: String,
    /// The road the ego and every actor move along.
    pub road: Road,
    /// The ego's position along the road at t = 0, metres.
    pub ego_s0_m: f64,
    /// The ego's speed along +s, m/s.
    pub ego_speed_mps: f64,
    /// The scene's objects, the ego not among them.
    pub actors: Vec<Actor>,
    /// Microseconds, first keyframe.
    pub start_us: i64,
}

impl SceneSpec {
    /// The ego's lane.
    pub const EGO_D_M: f64 = -1.75;

    /// `global_from_ego` at time `t_s` after the scene start: along the lane,
    /// with a little pitch and roll so that frames are never trivially flat.
    pub fn global_from_ego(&self, t_s: f64) -> Isometry3<f64> {
        let s = self.ego_s0_m + self.ego_speed_mps * t_s;
        let [x, y] = self.road.point(s, Self::EGO_D_M);
        let yaw = self.road.heading(s);
        let roll = 0.010 * (2.0 * PI * t_s / 3.1).sin();
        let pitch = 0.008 * (2.0 * PI * t_s / 2.3 + 0.4).sin();
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
        Isometry3::from_parts(Translation3::new(x, y, 0.0), r)
    }
}

/// A camera of the rig: mounting in the ego frame and intrinsics.
#[derive(Debug, Clone, Copy)]
pub struct CameraSpec {
    /// Which camera this is.
    pub channel: CameraChannel,
    /// Mounting position in the ego frame, metres.
    pub position_m: [f64; 3],
    /// Mounting yaw in the ego frame, radians counter-clockwise from +x (0 looks forward).
    pub yaw_rad: f64,
    /// Focal length in pixels, the same along x and y.
    pub focal_px: f64,
    /// Offset from the lidar timestamp at which this camera fires, microseconds.
    pub offset_us: i64,
    /// Image size in pixels (the principal point is its centre).
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// Full-size image width in pixels.
pub const IMAGE_W: u32 = 1600;
/// Full-size image height in pixels.
pub const IMAGE_H: u32 = 900;

/// The six cameras of the rig at full size, in [`CameraChannel::ALL`] order.
pub fn cameras() -> [CameraSpec; 6] {
    let deg = |d: f64| d.to_radians();
    [
        CameraSpec {
            channel: CameraChannel::Front,
            position_m: [1.72, 0.0, 1.51],
            yaw_rad: 0.0,
            focal_px: 1260.0,
            offset_us: -35_500,
            width: IMAGE_W,
            height: IMAGE_H,
        },
        CameraSpec {
            channel: CameraChannel::FrontRight,
            position_m: [1.55, -0.49, 1.52],
            yaw_rad: deg(-55.0),
            focal_px: 1260.0,
            offset_us: -27_600,
            width: IMAGE_W,
            height: IMAGE_H,
        },
        CameraSpec {
            channel: CameraChannel::FrontLeft,
            position_m: [1.52, 0.49, 1.51],
            yaw_rad: deg(55.0),
            focal_px: 1260.0,
            offset_us: -43_100,
            width: IMAGE_W,
            height: IMAGE_H,
        },
        CameraSpec {
            channel: CameraChannel::Back,
            position_m: [0.03, 0.0, 1.57],
            yaw_rad: PI,
            focal_px: 800.0,
            offset_us: -10_400,
            width: IMAGE_W,
            height: IMAGE_H,
        },
        CameraSpec {
            channel: CameraChannel::BackLeft,
            position_m: [1.03, 0.48, 1.56],
            yaw_rad: deg(110.0),
            focal_px: 1260.0,
            offset_us: -500,
            width: IMAGE_W,
            height: IMAGE_H,
        },
        CameraSpec {
            channel: CameraChannel::BackRight,
            position_m: [1.05, -0.48, 1.56],
            yaw_rad: deg(-110.0),
            focal_px: 1260.0,
            offset_us: -20_100,
            width: IMAGE_W,
            height: IMAGE_H,
        },
    ]
}

impl CameraSpec {
    /// The same camera with its image (and focal length) scaled by `f`.
    pub fn scaled(self, f: f64) -> CameraSpec {
        CameraSpec {
            focal_px: self.focal_px * f,
            width: (f64::from(self.width) * f).round() as u32,
            height: (f64::from(self.height) * f).round() as u32,
            ..self
        }
    }

    /// `ego_from_camera`: camera z forward along the mounting yaw, x right, y
    /// down, tilted 0.5 degrees towards the road.
    pub fn ego_from_camera(&self) -> Isometry3<f64> {
        // Columns: where the camera's x, y, z axes point in the ego frame at yaw 0.
        let base = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let tilt = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.5f64.to_radians());
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_rad) * tilt * base;
        let [x, y, z] = self.position_m;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    /// The camera matrix `K`: focal length `focal_px`, principal point at the image centre.
    pub fn intrinsic(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.focal_px,
            0.0,
            f64::from(self.width) / 2.0,
            0.0,
            self.focal_px,
            f64::from(self.height) / 2.0,
            0.0,
            0.0,
            1.0,
        )
    }
}

/// `ego_from_lidar`: LIDAR_TOP has x right and y forward, as in nuScenes.
pub fn ego_from_lidar() -> Isometry3<f64> {
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -FRAC_PI_2)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.003);
    Isometry3::from_parts(Translation3::new(0.94, 0.0, 1.84), r)
}

/// The three scenes of the bundled example data.
pub fn scenes() -> Vec<SceneSpec> {
    let a = |kind, s0_m, d_m, speed_mps| Actor {
        kind,
        s0_m,
        d_m,
        speed_mps,
        heading_offset_rad: 0.0,
    };
    let turned = |kind, s0_m, d_m, heading: f64| Actor {
        kind,
        s0_m,
        d_m,
        speed_mps: 0.0,
        heading_offset_rad: heading.to_radians(),
    };
    let base_us = 1_767_225_600_000_000; // 2026-01-01
    vec![
        SceneSpec {
            name: "synth-0001".into(),
            description: "Straight road, truck ahead, parked cars, construction zone with cones".into(),
            split: "train".into(),
            road: Road {
                origin: [600.0, 1200.0],
                heading0_rad: 30f64.to_radians(),
                curvature: 0.0,
                length_m: 320.0,
                lanes_per_direction: 2,
            },
            ego_s0_m: 90.0,
            ego_speed_mps: 7.0,
            start_us: base_us + 9 * 3_600_000_000,
            actors: vec![
                a(TRUCK, 118.0, -1.75, 6.0),
                a(CAR, 75.0, -1.75, 7.5),
                a(CAR_BLUE, 100.0, -5.25, 9.0),
                a(CAR_WHITE, 185.0, 1.75, -8.0),
                a(BUS, 230.0, 5.25, -6.0),
                a(MOTORCYCLE, 60.0, -5.25, 11.0),
                a(CAR, 130.0, -8.0, 0.0),
                a(CAR_WHITE, 137.0, -8.0, 0.0),
                a(CAR_BLUE, 112.0, 8.0, 0.0),
                turned(TRAILER, 165.0, 8.2, 180.0),
                a(CONE, 104.0, -7.3, 0.0),
                a(CONE, 108.0, -7.3, 0.0),
                a(CONE, 112.0, -7.3, 0.0),
                turned(BARRIER, 116.0, -7.6, 90.0),
                a(BARRIER, 145.0, -7.4, 0.0),
                a(CONSTRUCTION, 124.0, -8.0, 0.0),
                a(ADULT, 95.0, -10.5, 1.3),
                a(ADULT, 120.0, 10.6, -1.1),
                a(CHILD, 121.0, 10.0, -1.1),
                turned(ADULT, 142.0, -10.3, 90.0),
                a(BICYCLE, 80.0, -8.4, 4.0),
                turned(CART, 126.0, 10.8, 30.0),
            ],
        },
        SceneSpec {
            name: "synth-0002".into(),
            description: "Left curve, oncoming bus and cars, pedestrians, cyclist on the shoulder".into(),
            split: "train".into(),
            road: Road {
                origin: [900.0, 1500.0],
                heading0_rad: (-60f64).to_radians(),
                curvature: 1.0 / 160.0,
                length_m: 320.0,
                lanes_per_direction: 2,
            },
            ego_s0_m: 80.0,
            ego_speed_mps: 6.0,
            start_us: base_us + 11 * 3_600_000_000,
            actors: vec![
                a(CAR, 104.0, -1.75, 6.5),
                a(CAR_WHITE, 96.0, -5.25, 5.0),
                a(BUS, 170.0, 1.75, -7.0),
                a(CAR_BLUE, 140.0, 5.25, -9.0),
                a(CAR, 215.0, 1.75, -8.0),
                a(TRUCK, 55.0, -5.25, 7.0),
                a(CAR_WHITE, 118.0, 8.0, 0.0),
                a(CAR, 70.0, -8.0, 0.0),
                a(BICYCLE, 90.0, -8.3, 3.5),
                a(MOTORCYCLE, 150.0, -5.25, 8.0),
                a(ADULT, 100.0, 10.4, -1.4),
                a(ADULT, 130.0, -10.6, 1.2),
                turned(ADULT, 112.0, -10.2, -90.0),
                a(CHILD, 131.0, -10.0, 1.2),
                a(BARRIER, 98.0, 7.6, 0.0),
                a(CONE, 101.0, -7.5, 0.0),
                a(CONE, 104.0, -7.5, 0.0),
                turned(BARRIER, 107.0, -7.7, 90.0),
            ],
        },
        SceneSpec {
            name: "synth-0003".into(),
            description: "Right curve on a two-lane road, traffic ahead and behind, roadworks on the far shoulder".into(),
            split: "val".into(),
            road: Road {
                origin: [1300.0, 900.0],
                heading0_rad: 120f64.to_radians(),
                curvature: -1.0 / 220.0,
                length_m: 320.0,
                lanes_per_direction: 1,
            },
            ego_s0_m: 85.0,
            ego_speed_mps: 9.0,
            start_us: base_us + 14 * 3_600_000_000,
            actors: vec![
                a(CAR_BLUE, 112.0, -1.75, 8.5),
                a(CAR, 68.0, -1.75, 9.5),
                a(TRUCK, 150.0, -1.75, 8.0),
                a(CAR_WHITE, 200.0, 1.75, -10.0),
                a(CAR, 230.0, 1.75, -7.0),
                a(TRAILER, 280.0, 1.75, -6.0),
                a(CAR_WHITE, 110.0, -4.6, 0.0),
                turned(CONSTRUCTION, 140.0, 4.8, 180.0),
                a(CONE, 114.0, 4.0, 0.0),
                a(CONE, 118.0, 4.0, 0.0),
                turned(BARRIER, 122.0, 4.2, 90.0),
                a(ADULT, 105.0, -7.0, 1.5),
                a(ADULT, 150.0, 7.0, -1.2),
                a(MOTORCYCLE, 135.0, 1.75, -9.0),
                a(BICYCLE, 95.0, -4.3, 4.5),
                turned(CART, 122.0, -7.4, 45.0),
            ],
        },
    ]
}
