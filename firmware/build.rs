//! Compiles data/sample.csv (QMC5883L counts) into flash as little-endian f32 triples, and puts
//! memory.x where the linker finds it.
use std::io::Write;

fn main() {
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::copy("memory.x", out.join("memory.x")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=../data/sample.csv");
    let text = std::fs::read_to_string("../data/sample.csv").unwrap();
    let mut bytes = Vec::new();
    for line in text.lines().skip(3).filter(|l| !l.trim().is_empty()) {
        for v in line.split(',') {
            bytes.write_all(&v.trim().parse::<f32>().unwrap().to_le_bytes()).unwrap();
        }
    }
    std::fs::write(out.join("sample.f32"), bytes).unwrap();
}
