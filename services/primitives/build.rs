//! Embeds the shipped demonstrations (data/demos/<interaction>/*.csv) for the default model.

use std::path::Path;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/demos");
    println!("cargo:rerun-if-changed={}", root.display());
    let mut entries = vec![];
    let mut kinds: Vec<_> =
        std::fs::read_dir(&root).map(|r| r.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()).collect()).unwrap_or_default();
    kinds.sort();
    for k in kinds {
        let mut files: Vec<_> = std::fs::read_dir(&k)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        files.sort();
        for f in files {
            println!("cargo:rerun-if-changed={}", f.display());
            let rel = format!("{}/{}", k.file_name().unwrap().to_string_lossy(), f.file_name().unwrap().to_string_lossy());
            entries.push(format!("({rel:?}, include_str!({:?}))", f.canonicalize().unwrap().display().to_string()));
        }
    }
    let out = Path::new(&std::env::var("OUT_DIR").unwrap()).join("demos.rs");
    std::fs::write(out, format!("[{}]", entries.join(",\n"))).unwrap();
}
