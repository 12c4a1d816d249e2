//! Every shader the runtime can compile, composed (includes resolved, generated variants from
//! their tables), parses and validates with naga; and the list covers every file under shaders/.

use std::collections::BTreeSet;
use std::path::Path;

use bevrt::internals::gpu::wgsl;

/// naga's verdict on one WGSL text: None when it parses and validates.
fn naga_error(src: &str) -> Option<String> {
    let module = match naga::front::wgsl::parse_str(src) {
        Ok(m) => m,
        Err(e) => return Some(format!("parse: {}", e.emit_to_string(src))),
    };
    let mut v = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    );
    v.validate(&module)
        .err()
        .map(|e| format!("validate: {}", e.emit_to_string(src)))
}

#[test]
fn every_composed_shader_validates_with_naga() {
    let all = bevrt::all_shaders();
    let mut failures = Vec::new();
    let mut names = BTreeSet::new();
    for s in &all {
        assert!(names.insert(s.name), "two shaders named {}", s.name);
        assert!(
            !s.source.contains("#include"),
            "{}: an include left unresolved",
            s.name
        );
        if let Some(e) = naga_error(s.source) {
            failures.push(format!("{}: {e}", s.name));
        }
    }
    assert!(
        failures.is_empty(),
        "invalid shaders:\n{}",
        failures.join("\n")
    );
    // 36 hand-written files, 7 conv variants, matmul_sg, token_attention_sg (the other test
    // checks that every file is listed).
    assert!(all.len() >= 45, "only {} shaders listed", all.len());
}

#[test]
fn the_list_covers_every_shader_file_and_shared_part() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let listed: BTreeSet<&str> = bevrt::all_shaders().iter().map(|s| s.name).collect();
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) == Some("wgsl") {
            let stem = path.file_stem().unwrap().to_str().unwrap();
            assert!(
                listed.contains(stem),
                "{} is not in bevrt::all_shaders",
                path.display()
            );
        }
    }
    let parts: BTreeSet<&str> = wgsl::common_parts().collect();
    for e in std::fs::read_dir(dir.join("common")).unwrap() {
        let name = format!("common/{}", e.unwrap().file_name().to_str().unwrap());
        assert!(
            parts.contains(name.as_str()),
            "{name} is not a part gpu::wgsl knows"
        );
    }
}

#[test]
fn an_unknown_include_is_a_naga_error_naming_it() {
    let src = wgsl::compose("#include \"common/nope.wgsl\"\nfn f() {}\n", &[]);
    let e = naga_error(&src).expect("an unresolved include must not validate");
    assert!(src.contains("common/nope.wgsl"), "{src}");
    assert!(e.contains("unresolved_include"), "{e}");
}

#[test]
fn includes_resolve_once_and_nest() {
    let defs = [
        ("a", "#include \"b\"\nconst A: u32 = 1u;\n".to_string()),
        ("b", "const B: u32 = 2u;".to_string()),
    ];
    let src = wgsl::compose("#include \"a\"\n  #include \"b\"  \nfn f() {}\n", &defs);
    assert_eq!(src, "const B: u32 = 2u;\nconst A: u32 = 1u;\nfn f() {}\n");
}
