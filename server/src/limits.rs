//! Documented limits on what a request may contain. Requests beyond them
//! get INVALID_ARGUMENT (or RESOURCE_EXHAUSTED for message size, which the
//! transport enforces: `Config::max_message_bytes`, 32 MiB by default).

/// Most cells in a height map: 1024 x 1024 (8 MiB of f64 heights).
pub const MAX_GRID_CELLS: usize = 1 << 20;
/// Fewest cells along either axis.
pub const MIN_GRID_SIDE: u32 = 2;
/// Largest cell edge, metres.
pub const MAX_CELL: f64 = 10.0;
/// Largest absolute coordinate or height, metres.
pub const MAX_COORD: f64 = 1.0e6;
/// Longest site or stone name, characters.
pub const MAX_NAME_CHARS: usize = 128;
/// Longest id accepted in a request, bytes.
pub const MAX_ID_BYTES: usize = 128;
/// Most vertices in a registered mesh.
pub const MAX_MESH_VERTICES: usize = 100_000;
/// Most triangles in a registered mesh.
pub const MAX_MESH_TRIANGLES: usize = cairn_core::stone::limits::MAX_MESH_TRIANGLES;
/// Largest stone extent along any axis, metres (0.3 m): the paper's stones
/// are 3-4 cm and the arm carries 200 g, so anything past 30 cm is a unit
/// mistake.
pub const MAX_STONE_EXTENT: f64 = cairn_core::stone::limits::MAX_STONE_SIZE_M;
/// Smallest stone extent along any axis, metres (1 mm).
pub const MIN_STONE_EXTENT: f64 = cairn_core::stone::limits::MIN_STONE_SIZE_M;
/// Density range, kg/m^3.
pub const MIN_DENSITY: f64 = 100.0;
/// kg/m^3.
pub const MAX_DENSITY: f64 = 25_000.0;
/// Default and largest page sizes of list RPCs.
pub const DEFAULT_PAGE: u32 = 100;
/// Largest page.
pub const MAX_PAGE: u32 = 1000;
/// Most mesh samples per stone.
pub const MAX_MESH_SAMPLES: u32 = cairn_core::stone::limits::MAX_MESH_SAMPLES as u32;
