//! Generates the `pushback.v1` gRPC code from `proto/` with a vendored `protoc`, so a fresh machine
//! needs no system protobuf compiler. Also emits the descriptor set that server reflection serves.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protoc = protoc_bin_vendored::protoc_bin_path()?;
    // SAFETY: build scripts are single-threaded; nothing else reads the environment concurrently.
    unsafe { std::env::set_var("PROTOC", protoc) };
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let proto_dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?).join("../proto");
    let file = proto_dir.join("pushback/v1/pushback.proto");
    println!("cargo:rerun-if-changed={}", file.display());
    tonic_prost_build::configure()
        // Weights are broadcast to every actor: `Bytes` makes each subscriber's copy a refcount.
        .bytes(".pushback.v1.WeightsUpdate.safetensors")
        .file_descriptor_set_path(out.join("pushback_v1_descriptor.bin"))
        .compile_protos(&[file], &[proto_dir])?;
    Ok(())
}
