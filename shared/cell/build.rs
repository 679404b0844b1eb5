//! Bundles the shipped demonstrations (data/demos/<interaction>/*.csv) into one text file in
//! OUT_DIR, embedded once by `aip_cell::shipped` for the default model: each file starts with a
//! line `@@ <interaction>/<file>.csv`.

use std::path::Path;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/demos");
    println!("cargo:rerun-if-changed={}", root.display());
    let mut bundle = String::new();
    let mut kinds: Vec<_> =
        std::fs::read_dir(&root).map(|r| r.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()).collect()).unwrap_or_default();
    kinds.sort();
    for k in kinds {
        println!("cargo:rerun-if-changed={}", k.display());
        let mut files: Vec<_> = std::fs::read_dir(&k)
            .expect("read a demonstrations folder")
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        files.sort();
        for f in files {
            println!("cargo:rerun-if-changed={}", f.display());
            let rel = format!("{}/{}", k.file_name().unwrap().to_string_lossy(), f.file_name().unwrap().to_string_lossy());
            let text = std::fs::read_to_string(&f).expect("read a demonstration");
            bundle.push_str(&format!("@@ {rel}\n{}", text));
            if !text.ends_with('\n') {
                bundle.push('\n');
            }
        }
    }
    let out = Path::new(&std::env::var("OUT_DIR").unwrap()).join("demos.bundle");
    std::fs::write(out, bundle).unwrap();
}
