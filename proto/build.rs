//! Compiles `cairn/v1/*.proto` with protox (a pure-Rust protobuf compiler),
//! so a build needs no system `protoc`. The file descriptor set is kept for
//! gRPC reflection.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = [
        "cairn/v1/geometry.proto",
        "cairn/v1/robot.proto",
        "cairn/v1/params.proto",
        "cairn/v1/site.proto",
        "cairn/v1/stone.proto",
        "cairn/v1/mars.proto",
        "cairn/v1/plan.proto",
        "cairn/v1/placement.proto",
        "cairn/v1/planner.proto",
    ];
    for f in &files {
        println!("cargo:rerun-if-changed={f}");
    }
    let descriptors = protox::compile(files, ["."])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let descriptor_path = out.join("cairn_v1_descriptor.bin");
    std::fs::write(&descriptor_path, prost::Message::encode_to_vec(&descriptors))?;
    tonic_prost_build::configure()
        .type_attribute(".cairn.v1", "#[derive(serde::Serialize)]")
        .compile_fds(descriptors)?;
    Ok(())
}
