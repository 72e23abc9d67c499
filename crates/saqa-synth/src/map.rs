//! The map-expansion JSON and the drivable-area raster of a world's roads.

use nalgebra::Vector3;
use serde_json::{Value, json};

use super::SynthError;
use super::schema::token;
use super::world::{self, LANE_WIDTH_M, SceneSpec};
use super::writer::Writer;

/// The map-expansion JSON (drivable area, road segments, lanes as polygons
/// along each road) and a 1 px/m raster of the drivable area for the map PNG.
pub(super) fn write_map(
    w: &mut Writer,
    scenes: &[SceneSpec],
    map_token: &str,
    location: &str,
) -> Result<(), SynthError> {
    let mut nodes = Vec::new();
    let mut polygons = Vec::new();
    let mut drivable = Vec::new();
    let mut road_segments = Vec::new();
    let mut lanes = Vec::new();
    let mut band = |name: String, road: &world::Road, d0: f64, d1: f64| -> String {
        let steps = ((road.length_m + 60.0) / 5.0) as usize;
        let s_at = |i: usize| -30.0 + 5.0 * i as f64;
        let mut ring = Vec::new();
        for i in 0..=steps {
            ring.push(road.point(s_at(i), d0));
        }
        for i in (0..=steps).rev() {
            ring.push(road.point(s_at(i), d1));
        }
        let mut node_tokens = Vec::new();
        for (i, [x, y]) in ring.iter().enumerate() {
            let t = token(&["node", &name, &i.to_string()]);
            nodes.push(json!({"token": t, "x": x, "y": y}));
            node_tokens.push(t);
        }
        let pt = token(&["polygon", &name]);
        polygons.push(json!({"token": pt, "exterior_node_tokens": node_tokens, "holes": []}));
        pt
    };
    for spec in scenes {
        let p = band(
            format!("{}/road", spec.name.as_str()),
            &spec.road,
            -spec.road.road_half_width(),
            spec.road.road_half_width(),
        );
        drivable.push(
            json!({"token": token(&["drivable_area", spec.name.as_str()]), "polygon_tokens": [p]}),
        );
        road_segments.push(json!({"token": token(&["road_segment", spec.name.as_str()]), "polygon_token": p, "is_intersection": false}));
        for (li, d) in spec.road.lane_offsets().iter().enumerate() {
            let p = band(
                format!("{}/lane{li}", spec.name.as_str()),
                &spec.road,
                d - LANE_WIDTH_M / 2.0,
                d + LANE_WIDTH_M / 2.0,
            );
            lanes.push(json!({"token": token(&["lane", spec.name.as_str(), &li.to_string()]), "polygon_token": p, "lane_type": "CAR"}));
        }
    }
    // Raster bounds: all nodes, 1 px per metre.
    let xs = nodes.iter().filter_map(|n| n["x"].as_f64());
    let ys = nodes.iter().filter_map(|n| n["y"].as_f64());
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (x0, y0) = (x0.floor() - 10.0, y0.floor() - 10.0);
    let (width, height) = ((x1 - x0) as u32 + 20, (y1 - y0) as u32 + 20);
    let mut raster = vec![0u8; (width * height) as usize];
    // Each road's pixels, searched within its own bounding box (sampled every
    // metre along both edges, padded): a pixel is on the map where any road
    // covers it, as if every pixel were tested against every road.
    for s in scenes {
        let (half, road) = (s.road.road_half_width(), &s.road);
        let edge = (0..=(road.length_m as usize + 60))
            .flat_map(|i| [-half, half].map(|d| road.point(i as f64 - 30.0, d)));
        let (mut bx0, mut by0, mut bx1, mut by1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for [x, y] in edge {
            (bx0, by0, bx1, by1) = (bx0.min(x), by0.min(y), bx1.max(x), by1.max(y));
        }
        let col = |x: f64| {
            (
                (x - 2.0 - x0).floor().max(0.0) as u32,
                ((x + 2.0 - x0).ceil().max(0.0) as u32).min(width),
            )
        };
        let (c0, c1) = (col(bx0).0, col(bx1).1);
        let (r0, r1) = (
            ((by0 - 2.0 - y0).floor().max(0.0) as u32).min(height),
            ((by1 + 2.0 - y0).ceil().max(0.0) as u32).min(height),
        );
        // Rows counted from the bottom (y0) here; row 0 of the image is the top.
        for yi in r0..r1 {
            let row = height - 1 - yi;
            for c in c0..c1 {
                let (x, y) = (x0 + c as f64 + 0.5, y0 + yi as f64 + 0.5);
                let (sa, d) = road.to_sd(x, y);
                if d.abs() <= half && (-30.0..=road.length_m + 30.0).contains(&sa) {
                    raster[(row * width + c) as usize] = 255;
                }
            }
        }
    }
    let mut png = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut png);
    let png_path = format!("nuscenes/maps/{map_token}.png");
    image::ImageEncoder::write_image(enc, &raster, width, height, image::ExtendedColorType::L8)
        .map_err(|e| SynthError::Encode {
            path: w.root.join(&png_path),
            message: e.to_string(),
        })?;
    w.write(&png_path, &png)?;
    let empty: Vec<Value> = Vec::new();
    w.json(
        &format!("nuscenes/maps/expansion/{location}.json"),
        &json!({
            "version": "1.3", "canvas_edge": [width, height],
            "node": nodes, "line": empty, "polygon": polygons,
            "drivable_area": drivable, "road_segment": road_segments, "road_block": empty, "lane": lanes,
            "ped_crossing": empty, "walkway": empty, "stop_line": empty, "carpark_area": empty,
            "road_divider": empty, "lane_divider": empty, "traffic_light": empty,
            "lane_connector": empty, "arcline_path_3": {}, "connectivity": {},
        }),
    )?;
    let _ = Vector3::<f64>::zeros();
    Ok(())
}
