//! Geometry shared by the planner core: height maps, triangle meshes and
//! their mass properties, and mesh file formats, distances to polylines.
//!
//! Plain types and functions: no tokio, no SQL.

pub mod heightmap;
pub mod mesh;
pub mod mesh_io;
pub mod polyline;
pub mod repair;

pub use heightmap::HeightMap;
pub use mesh::{MassProperties, MeshError, TriMesh};
