//! Request validation: every field a client can send is checked here, and
//! each failure names the field and the problem.

use crate::error::ServiceError;
use cairn_core::geom::{HeightMap, TriMesh};
use crate::limits::*;
use cairn_core::params::Bounds;
use cairn_core::model::{ArmModel, Pose2D, RobotModel, Wrist};
use cairn_proto::v1 as pb;
use nalgebra::{Point3, UnitQuaternion, Vector2, Vector3};

type Result<T> = std::result::Result<T, ServiceError>;

fn bad(field: &str, problem: impl Into<String>) -> ServiceError {
    ServiceError::invalid(field, problem)
}

/// `v` is a finite number.
pub fn finite(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() { Ok(v) } else { Err(bad(field, format!("must be a finite number, got {v}"))) }
}

/// `v` is finite and in `[lo, hi]`.
pub fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<f64> {
    Bounds::Range(lo, hi).check(v).map_err(|p| bad(field, p))?;
    Ok(v)
}

/// `v` is finite, > 0 and <= `hi`.
pub fn positive(field: &str, v: f64, hi: f64) -> Result<f64> {
    Bounds::Positive(hi).check(v).map_err(|p| bad(field, p))?;
    Ok(v)
}

/// An integer in `[lo, hi]`.
pub fn count(field: &str, v: u32, lo: u32, hi: u32) -> Result<u32> {
    Bounds::Count(lo, hi).check(v as f64).map_err(|p| bad(field, p))?;
    Ok(v)
}

/// A required message field.
pub fn required<'a, T>(field: &str, v: Option<&'a T>) -> Result<&'a T> {
    v.ok_or_else(|| bad(field, "is required"))
}

/// A name of 1 to [`MAX_NAME_CHARS`] characters without control characters;
/// empty allowed when `!required`.
pub fn name(field: &str, s: &str, required: bool) -> Result<()> {
    if s.trim().is_empty() {
        return if required { Err(bad(field, "must not be empty")) } else { Ok(()) };
    }
    let n = s.chars().count();
    if n > MAX_NAME_CHARS {
        return Err(bad(field, format!("is {n} characters long; the limit is {MAX_NAME_CHARS}")));
    }
    if s.chars().any(char::is_control) {
        return Err(bad(field, "must not contain control characters"));
    }
    Ok(())
}

/// A non-empty id of at most [`MAX_ID_BYTES`] bytes.
pub fn id(field: &str, s: &str) -> Result<()> {
    if s.is_empty() {
        return Err(bad(field, "is required"));
    }
    if s.len() > MAX_ID_BYTES {
        return Err(bad(field, format!("is {} bytes long; ids are at most {MAX_ID_BYTES}", s.len())));
    }
    Ok(())
}

/// A page size: 0 means the default.
pub fn page_size(field: &str, v: u32) -> Result<u32> {
    match v {
        0 => Ok(DEFAULT_PAGE),
        v if v <= MAX_PAGE => Ok(v),
        v => Err(bad(field, format!("must be at most {MAX_PAGE}, got {v}"))),
    }
}

/// A height map within the grid limits, with finite values.
pub fn height_map(field: &str, m: &pb::HeightMap) -> Result<HeightMap> {
    let pb::HeightMap { nx, ny, cell, origin_x, origin_y, heights } = m;
    if *nx < MIN_GRID_SIDE || *ny < MIN_GRID_SIDE {
        return Err(bad(&format!("{field}.nx"), format!("the grid must be at least {MIN_GRID_SIDE} x {MIN_GRID_SIDE}, got {nx} x {ny}")));
    }
    let cells = *nx as u64 * *ny as u64;
    if cells > MAX_GRID_CELLS as u64 {
        return Err(bad(&format!("{field}.nx"), format!("a {nx} x {ny} grid has {cells} cells; the limit is {MAX_GRID_CELLS}")));
    }
    positive(&format!("{field}.cell"), *cell, MAX_CELL)?;
    in_range(&format!("{field}.origin_x"), *origin_x, -MAX_COORD, MAX_COORD)?;
    in_range(&format!("{field}.origin_y"), *origin_y, -MAX_COORD, MAX_COORD)?;
    if heights.len() as u64 != cells {
        return Err(bad(&format!("{field}.heights"), format!("has {} values, but nx * ny = {nx} * {ny} = {cells}", heights.len())));
    }
    if let Some(i) = heights.iter().position(|h| !h.is_finite() || h.abs() > MAX_COORD) {
        return Err(bad(&format!("{field}.heights[{i}]"), format!("must be a finite height within {MAX_COORD} m, got {}", heights[i])));
    }
    Ok(HeightMap { nx: *nx as usize, ny: *ny as usize, cell: *cell, origin_x: *origin_x, origin_y: *origin_y, heights: heights.clone() })
}

/// The same grid shape as a site's.
pub fn same_grid(field: &str, m: &HeightMap, site: &pb::Site) -> Result<()> {
    let same = m.nx == site.nx as usize
        && m.ny == site.ny as usize
        && m.cell == site.cell
        && m.origin_x == site.origin_x
        && m.origin_y == site.origin_y;
    if !same {
        return Err(bad(
            field,
            format!(
                "grid {} x {} cell {} origin ({}, {}) differs from the site's {} x {} cell {} origin ({}, {})",
                m.nx, m.ny, m.cell, m.origin_x, m.origin_y, site.nx, site.ny, site.cell, site.origin_x, site.origin_y
            ),
        ));
    }
    Ok(())
}

/// A planar pose on the map.
pub fn pose2d_on_map(field: &str, p: &pb::Pose2D, map: &HeightMap) -> Result<Pose2D> {
    let x = finite(&format!("{field}.x"), p.x)?;
    let y = finite(&format!("{field}.y"), p.y)?;
    let yaw = in_range(&format!("{field}.yaw"), p.yaw, -1.0e3, 1.0e3)?;
    if !map.contains(x, y) {
        let (x0, y0, x1, y1) = map.bounds();
        return Err(bad(field, format!("({x}, {y}) is off the map, which spans x [{x0}, {x1}] and y [{y0}, {y1}]")));
    }
    Ok(Pose2D { x, y, yaw })
}

/// A stone pose: finite position and a quaternion of norm near 1, which
/// is normalised.
pub fn pose(field: &str, p: &pb::Pose) -> Result<(Vector3<f64>, UnitQuaternion<f64>)> {
    let pos = required(&format!("{field}.position"), p.position.as_ref())?;
    let q = required(&format!("{field}.orientation"), p.orientation.as_ref())?;
    let v = Vector3::new(
        in_range(&format!("{field}.position.x"), pos.x, -MAX_COORD, MAX_COORD)?,
        in_range(&format!("{field}.position.y"), pos.y, -MAX_COORD, MAX_COORD)?,
        in_range(&format!("{field}.position.z"), pos.z, -MAX_COORD, MAX_COORD)?,
    );
    for (k, c) in [("x", q.x), ("y", q.y), ("z", q.z), ("w", q.w)] {
        finite(&format!("{field}.orientation.{k}"), c)?;
    }
    let quat = nalgebra::Quaternion::new(q.w, q.x, q.y, q.z);
    let n = quat.norm();
    if (n - 1.0).abs() > 1e-3 {
        return Err(bad(&format!("{field}.orientation"), format!("must be a unit quaternion, got norm {n}")));
    }
    Ok((v, UnitQuaternion::from_quaternion(quat)))
}

/// The robot model, with Cairn's default rover when unset. Returns the
/// resolved message (as stored) and the domain model.
pub fn robot(field: &str, r: Option<&pb::RobotModel>) -> Result<(pb::RobotModel, RobotModel)> {
    let Some(r) = r else {
        let m = RobotModel::default();
        return Ok((pb::RobotModel::from(&m), m));
    };
    let pb::RobotModel {
        length,
        width,
        wheel_contacts,
        ground_clearance,
        max_pitch,
        max_roll,
        max_step_height,
        mass,
        max_slope,
        arm,
        wheel_radius,
        wrist,
    } = r;
    let f = |k: &str| format!("{field}.{k}");
    let wrist = match pb::Wrist::try_from(*wrist) {
        Ok(pb::Wrist::Unspecified | pb::Wrist::YawOnly) => Wrist::YawOnly,
        Ok(pb::Wrist::Free) => Wrist::Free,
        Err(_) => return Err(bad(&f("wrist"), format!("unknown wrist {wrist}; use WRIST_YAW_ONLY (1) or WRIST_FREE (2)"))),
    };
    let length = positive(&f("length"), *length, 10.0)?;
    let width = positive(&f("width"), *width, 10.0)?;
    if wheel_contacts.len() < 3 {
        return Err(bad(&f("wheel_contacts"), format!("needs at least 3 contact points, got {}", wheel_contacts.len())));
    }
    if wheel_contacts.len() > 64 {
        return Err(bad(&f("wheel_contacts"), format!("at most 64 contact points, got {}", wheel_contacts.len())));
    }
    let mut wheels = Vec::with_capacity(wheel_contacts.len());
    for (i, w) in wheel_contacts.iter().enumerate() {
        let wx = finite(&f(&format!("wheel_contacts[{i}].x")), w.x)?;
        let wy = finite(&f(&format!("wheel_contacts[{i}].y")), w.y)?;
        if wx.abs() > length / 2.0 + 1e-9 || wy.abs() > width / 2.0 + 1e-9 {
            return Err(bad(&f(&format!("wheel_contacts[{i}]")), format!("({wx}, {wy}) lies outside the {length} x {width} footprint")));
        }
        wheels.push(Vector2::new(wx, wy));
    }
    // Contacts must span an area, or the robot cannot stand.
    let span = wheels.iter().skip(1).any(|b| {
        wheels.iter().skip(1).any(|c| {
            let (ab, ac) = (b - wheels[0], c - wheels[0]);
            (ab.x * ac.y - ab.y * ac.x).abs() > 1e-9
        })
    });
    if !span {
        return Err(bad(&f("wheel_contacts"), "the contact points are collinear; the robot could not stand"));
    }
    let half_pi = std::f64::consts::FRAC_PI_2;
    let ground_clearance = in_range(&f("ground_clearance"), *ground_clearance, 0.0, 10.0)?;
    let max_pitch = finite(&f("max_pitch"), *max_pitch)?;
    if max_pitch <= 0.0 || max_pitch >= half_pi {
        return Err(bad(&f("max_pitch"), format!("must be in (0, pi/2) radians, got {max_pitch}")));
    }
    let max_roll = finite(&f("max_roll"), *max_roll)?;
    if max_roll <= 0.0 || max_roll >= half_pi {
        return Err(bad(&f("max_roll"), format!("must be in (0, pi/2) radians, got {max_roll}")));
    }
    let max_step_height = in_range(&f("max_step_height"), *max_step_height, 0.0, 10.0)?;
    let mass = positive(&f("mass"), *mass, 1.0e5)?;
    let max_slope = match max_slope {
        Some(s) => positive(&f("max_slope"), *s, 100.0)?,
        None => max_pitch.tan(),
    };
    let wheel_radius = match wheel_radius {
        Some(w) => in_range(&f("wheel_radius"), *w, 0.0, 0.5)?,
        None => 0.0,
    };
    let arm = match arm {
        None => ArmModel::default(),
        Some(a) => {
            let pb::ArmModel { mount, min_reach, max_reach, min_height, max_height, max_payload } = a;
            let af = |k: &str| format!("{field}.arm.{k}");
            let mount = match mount {
                None => ArmModel::default().mount,
                Some(m) => [
                    in_range(&af("mount.x"), m.x, -10.0, 10.0)?,
                    in_range(&af("mount.y"), m.y, -10.0, 10.0)?,
                    in_range(&af("mount.z"), m.z, -10.0, 10.0)?,
                ],
            };
            let min_reach = in_range(&af("min_reach"), *min_reach, 0.0, 10.0)?;
            let max_reach = positive(&af("max_reach"), *max_reach, 10.0)?;
            if max_reach <= min_reach {
                return Err(bad(&af("max_reach"), format!("must exceed min_reach {min_reach}, got {max_reach}")));
            }
            let min_height = in_range(&af("min_height"), *min_height, -10.0, 10.0)?;
            let max_height = in_range(&af("max_height"), *max_height, -10.0, 10.0)?;
            if max_height <= min_height {
                return Err(bad(&af("max_height"), format!("must exceed min_height {min_height}, got {max_height}")));
            }
            let max_payload = positive(&af("max_payload"), *max_payload, 1.0e4)?;
            ArmModel { mount, min_reach, max_reach, min_height, max_height, max_payload }
        }
    };
    let model = RobotModel { length, width, wheel_contacts: wheels, ground_clearance, max_pitch, max_roll, max_step_height, mass, max_slope, arm, wheel_radius, wrist };
    Ok((pb::RobotModel::from(&model), model))
}

fn point_in_polygon(x: f64, y: f64, poly: &[(f64, f64)]) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (xi, yi) = poly[i];
        let (xj, yj) = poly[j];
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// The target area as sorted cell indices of the map.
pub fn target_cells(field: &str, t: Option<&pb::TargetArea>, map: &HeightMap) -> Result<Vec<usize>> {
    let t = required(field, t)?;
    match &t.area {
        None => Err(bad(field, "needs a polygon or a set of cells")),
        Some(pb::target_area::Area::Polygon(p)) => {
            let f = format!("{field}.polygon.vertices");
            if p.vertices.len() < 3 {
                return Err(bad(&f, format!("a polygon needs at least 3 vertices, got {}", p.vertices.len())));
            }
            if p.vertices.len() > 10_000 {
                return Err(bad(&f, format!("at most 10000 vertices, got {}", p.vertices.len())));
            }
            let (x0, y0, x1, y1) = map.bounds();
            let mut poly = Vec::with_capacity(p.vertices.len());
            for (i, v) in p.vertices.iter().enumerate() {
                let x = finite(&format!("{f}[{i}].x"), v.x)?;
                let y = finite(&format!("{f}[{i}].y"), v.y)?;
                if x < x0 || x > x1 || y < y0 || y > y1 {
                    return Err(bad(&format!("{f}[{i}]"), format!("({x}, {y}) is off the map, which spans x [{x0}, {x1}] and y [{y0}, {y1}]")));
                }
                poly.push((x, y));
            }
            let cells: Vec<usize> = (0..map.len())
                .filter(|&i| {
                    let (ix, iy) = map.coords(i);
                    let (x, y) = map.cell_center(ix, iy);
                    point_in_polygon(x, y, &poly)
                })
                .collect();
            if cells.is_empty() {
                return Err(bad(&format!("{field}.polygon"), "covers no cell centre of the map"));
            }
            Ok(cells)
        }
        Some(pb::target_area::Area::Cells(c)) => {
            let f = format!("{field}.cells.indices");
            if c.indices.is_empty() {
                return Err(bad(&f, "must name at least one cell"));
            }
            let mut seen = vec![false; map.len()];
            for (i, &ix) in c.indices.iter().enumerate() {
                let ix = ix as usize;
                if ix >= map.len() {
                    return Err(bad(&format!("{f}[{i}]"), format!("cell {ix} is off the map, which has {} cells", map.len())));
                }
                if std::mem::replace(&mut seen[ix], true) {
                    return Err(bad(&format!("{f}[{i}]"), format!("cell {ix} is listed twice")));
                }
            }
            Ok((0..map.len()).filter(|&i| seen[i]).collect())
        }
    }
}

/// A mesh message within the size limits, as a closed solid.
pub fn mesh(field: &str, m: &pb::Mesh) -> Result<(TriMesh, Vec<String>)> {
    if !m.vertices.len().is_multiple_of(3) {
        return Err(bad(&format!("{field}.vertices"), format!("has {} values, not a multiple of 3", m.vertices.len())));
    }
    if !m.triangles.len().is_multiple_of(3) {
        return Err(bad(&format!("{field}.triangles"), format!("has {} indices, not a multiple of 3", m.triangles.len())));
    }
    if let Some(i) = m.vertices.iter().position(|v| !v.is_finite()) {
        return Err(bad(&format!("{field}.vertices[{i}]"), format!("must be finite, got {}", m.vertices[i])));
    }
    solid(field, TriMesh::from_flat(&m.vertices, &m.triangles))
}

/// A parsed mesh within the size limits, repaired as files need
/// ([`cairn_core::geom::repair`]: welded seams, degenerate and duplicate
/// faces dropped, winding made consistent and outward), then closed, with
/// positive volume and a stone-sized extent. Returns it with the repair
/// notes. A mesh with a hole is refused, saying where.
pub fn solid(field: &str, mesh: TriMesh) -> Result<(TriMesh, Vec<String>)> {
    if mesh.vertices.len() > MAX_MESH_VERTICES {
        return Err(bad(field, format!("has {} vertices; the limit is {MAX_MESH_VERTICES}", mesh.vertices.len())));
    }
    if mesh.triangles.len() > MAX_MESH_TRIANGLES {
        return Err(bad(field, format!("has {} triangles; the limit is {MAX_MESH_TRIANGLES}", mesh.triangles.len())));
    }
    let (mesh, notes) = cairn_core::geom::repair::repair(&mesh);
    if let Err(e) = mesh.validate_closed() {
        let why = match e {
            cairn_core::geom::MeshError::NotClosed(..) => cairn_core::geom::repair::describe_hole(&mesh).unwrap_or_else(|| e.to_string()),
            _ => e.to_string(),
        };
        return Err(bad(field, why));
    }
    let ext = mesh.extents();
    let longest = ext.max();
    if longest > MAX_STONE_EXTENT {
        return Err(bad(field, format!("the stone is {longest:.3} m long; the limit is {MAX_STONE_EXTENT} m{}", unit_hint(longest))));
    }
    if ext.min() < MIN_STONE_EXTENT {
        return Err(bad(field, format!("the stone is only {:.4} m thick; the smallest allowed is {MIN_STONE_EXTENT} m{}", ext.min(), unit_hint(longest))));
    }
    Ok((mesh, notes))
}

/// For a stone of the wrong size, the unit its file is likely in: the
/// first of millimetres, centimetres, inches and decimetres that brings a
/// `longest` of file units to a stone's size (1 to 30 cm).
fn unit_hint(longest: f64) -> String {
    const UNITS: [(&str, f64); 4] = [("millimetres", 0.001), ("centimetres", 0.01), ("inches", 0.0254), ("decimetres", 0.1)];
    UNITS
        .iter()
        .find(|(_, s)| (0.01..=0.3).contains(&(longest * s)))
        .map_or_else(
            || " (is the mesh in metres? set mesh_file.scale)".to_string(),
            |(unit, s)| format!(": if the file is in {unit}, pass mesh_file.scale {s}"),
        )
}

/// A point as a nalgebra point, finite.
pub fn vec3(field: &str, v: &pb::Vec3) -> Result<Point3<f64>> {
    Ok(Point3::new(
        in_range(&format!("{field}.x"), v.x, -MAX_COORD, MAX_COORD)?,
        in_range(&format!("{field}.y"), v.y, -MAX_COORD, MAX_COORD)?,
        in_range(&format!("{field}.z"), v.z, -MAX_COORD, MAX_COORD)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> HeightMap {
        HeightMap::flat(10, 10, 0.1, 0.0)
    }

    #[test]
    fn polygon_target_selects_covered_cells() {
        let t = pb::TargetArea {
            area: Some(pb::target_area::Area::Polygon(pb::Polygon {
                vertices: vec![
                    pb::Vec2 { x: 0.55, y: 0.55 },
                    pb::Vec2 { x: 0.85, y: 0.55 },
                    pb::Vec2 { x: 0.85, y: 0.85 },
                    pb::Vec2 { x: 0.55, y: 0.85 },
                ],
            })),
        };
        let cells = target_cells("target", Some(&t), &map()).unwrap();
        assert_eq!(cells, vec![66, 67, 68, 76, 77, 78, 86, 87, 88]);
    }

    #[test]
    fn errors_name_the_field() {
        let mut hm = pb::HeightMap { nx: 3, ny: 3, cell: 0.1, origin_x: 0.0, origin_y: 0.0, heights: vec![0.0; 9] };
        hm.heights[4] = f64::NAN;
        let e = height_map("height_map", &hm).unwrap_err().to_string();
        assert!(e.starts_with("height_map.heights[4]:"), "{e}");
        hm.heights[4] = 0.0;
        hm.cell = 0.0;
        assert!(height_map("height_map", &hm).unwrap_err().to_string().starts_with("height_map.cell:"));
        let e = pose2d_on_map("start", &pb::Pose2D { x: 5.0, y: 0.0, yaw: 0.0 }, &map()).unwrap_err().to_string();
        assert!(e.contains("start") && e.contains("off the map"), "{e}");
        assert!(name("name", &"x".repeat(129), true).is_err());
        assert!(name("name", "  ", true).is_err());
    }

    #[test]
    fn default_robot_round_trips_through_validation() {
        let (pb_robot, model) = robot("robot", None).unwrap();
        let (again, model2) = robot("robot", Some(&pb_robot)).unwrap();
        assert_eq!(pb_robot, again);
        assert_eq!(model, model2);
    }
}
