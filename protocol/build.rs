//! Compiles `proto/*.proto` with protox (pure Rust, no `protoc` needed) and prost.
fn main() {
    let protos: Vec<std::path::PathBuf> = std::fs::read_dir("proto")
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "proto"))
                .collect()
        })
        .unwrap_or_default();
    println!("cargo:rerun-if-changed=proto");
    if protos.is_empty() {
        return;
    }
    let fds = protox::compile(&protos, ["proto"]).expect("compile .proto files");
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    std::fs::write(
        out.join("descriptors.bin"),
        prost::Message::encode_to_vec(&fds),
    )
    .expect("write descriptor set");
    prost_build::Config::new()
        .compile_fds(fds)
        .expect("generate prost code");
}
