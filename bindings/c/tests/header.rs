//! The C header `include/vortex_fmm.h` (and the Fortran module) against the Rust exports: every
//! exported function is declared and vice versa, every status and kernel code has the same value,
//! and the `#[repr(C)]` structs list the same fields in the same order (in C, Fortran and the
//! Julia example's copy of the options).

use std::collections::BTreeSet;

use vortex_fmm_c::{
    VFMM_ERR_ALIASING, VFMM_ERR_INTERNAL, VFMM_ERR_INVALID_CORE_SIZE, VFMM_ERR_INVALID_HANDLE, VFMM_ERR_INVALID_IMAGES,
    VFMM_ERR_INVALID_PARAMS, VFMM_ERR_LENGTH_MISMATCH, VFMM_ERR_NON_FINITE, VFMM_ERR_NULL_POINTER,
    VFMM_ERR_OUT_OF_RANGE, VFMM_ERR_UNKNOWN_KERNEL, VFMM_KERNEL_GAUSSIAN, VFMM_KERNEL_ROSENHEAD_MOORE,
    VFMM_KERNEL_SINGULAR, VFMM_KERNEL_WINCKELMANS_LEONARD, VFMM_MAX_THREADS, VFMM_OK,
};

const HEADER: &str = include_str!("../include/vortex_fmm.h");
const FORTRAN: &str = include_str!("../include/vortex_fmm.f90");
const SOURCE: &str = include_str!("../src/lib.rs");
const JULIA: &str = include_str!("../examples/ring.jl");

const CODES: [(&str, i32); 17] = [
    ("VFMM_OK", VFMM_OK),
    ("VFMM_ERR_NULL_POINTER", VFMM_ERR_NULL_POINTER),
    ("VFMM_ERR_NON_FINITE", VFMM_ERR_NON_FINITE),
    ("VFMM_ERR_INVALID_CORE_SIZE", VFMM_ERR_INVALID_CORE_SIZE),
    ("VFMM_ERR_INVALID_PARAMS", VFMM_ERR_INVALID_PARAMS),
    ("VFMM_ERR_INVALID_IMAGES", VFMM_ERR_INVALID_IMAGES),
    ("VFMM_ERR_UNKNOWN_KERNEL", VFMM_ERR_UNKNOWN_KERNEL),
    ("VFMM_ERR_LENGTH_MISMATCH", VFMM_ERR_LENGTH_MISMATCH),
    ("VFMM_ERR_OUT_OF_RANGE", VFMM_ERR_OUT_OF_RANGE),
    ("VFMM_ERR_ALIASING", VFMM_ERR_ALIASING),
    ("VFMM_ERR_INVALID_HANDLE", VFMM_ERR_INVALID_HANDLE),
    ("VFMM_ERR_INTERNAL", VFMM_ERR_INTERNAL),
    ("VFMM_MAX_THREADS", VFMM_MAX_THREADS),
    ("VFMM_KERNEL_SINGULAR", VFMM_KERNEL_SINGULAR),
    ("VFMM_KERNEL_GAUSSIAN", VFMM_KERNEL_GAUSSIAN),
    ("VFMM_KERNEL_ROSENHEAD_MOORE", VFMM_KERNEL_ROSENHEAD_MOORE),
    ("VFMM_KERNEL_WINCKELMANS_LEONARD", VFMM_KERNEL_WINCKELMANS_LEONARD),
];

/// The identifier that starts `s` (letters, digits, underscores).
fn ident(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

#[test]
fn every_exported_function_is_declared_in_the_header() {
    let exported: BTreeSet<&str> = SOURCE.split("extern \"C\" fn ").skip(1).map(ident).collect();
    let declared: BTreeSet<&str> = HEADER
        .match_indices("vfmm_")
        .map(|(i, _)| ident(&HEADER[i..]))
        .filter(|name| HEADER.contains(&format!("{name}(")))
        .collect();
    assert!(exported.len() >= 14, "{exported:?}");
    assert_eq!(exported, declared);
}

#[test]
fn status_and_kernel_codes_match() {
    for (name, value) in CODES {
        let define = format!("#define {name} {value}");
        assert!(HEADER.contains(&define), "header lacks `{define}`");
        assert!(
            FORTRAN.contains(&format!("{name} = {value}")),
            "Fortran module lacks `{name} = {value}`"
        );
    }
    for (i, name) in vortex_fmm::dynamic::KERNEL_NAMES.iter().enumerate() {
        let code = format!("VFMM_KERNEL_{}", name.to_ascii_uppercase().replace('-', "_"));
        assert!(HEADER.contains(&format!("#define {code} {i}")), "{code}");
    }
}

/// The field names of `struct <name> { ... }` in C, or of `pub struct <name> { ... }` in Rust.
fn fields(text: &str, opener: &str) -> Vec<String> {
    let start = text.find(opener).unwrap_or_else(|| panic!("no {opener}"));
    let body = &text[start..];
    let body = &body[body.find('{').unwrap() + 1..body.find('}').unwrap()];
    // Drop C block comments (which may span lines), then line comments.
    let mut code = String::new();
    let mut rest = body;
    while let Some(open) = rest.find("/*") {
        code.push_str(&rest[..open]);
        rest = &rest[open + rest[open..].find("*/").expect("closed comment") + 2..];
    }
    code.push_str(rest);
    code.lines()
        .map(|l| l.split("//").next().unwrap().trim())
        .filter(|l| !l.is_empty())
        .flat_map(|l| {
            let decl = l.trim_start_matches("pub ");
            match decl.split_once(':') {
                Some((name, _)) => vec![name.trim().to_string()],
                // C: `type a, b;` or `type a;`
                None => decl
                    .trim_end_matches(';')
                    .split_whitespace()
                    .skip(1)
                    .collect::<String>()
                    .split(',')
                    .map(str::to_string)
                    .collect(),
            }
        })
        .collect()
}

#[test]
fn structs_have_the_same_fields_in_the_same_order() {
    for (c, rust) in [
        ("typedef struct vfmm_options {", "pub struct VfmmOptions {"),
        ("typedef struct vfmm_stats {", "pub struct VfmmStats {"),
    ] {
        let a = fields(HEADER, c);
        let b = fields(SOURCE, rust);
        assert!(a.len() >= 5);
        assert_eq!(a, b, "{c}");
    }
}

/// The field names between the line `opener` and the next line `end` (Fortran `type, bind(c) ::
/// x` … `end type`: `kind :: a, b`; Julia `struct X` … `end`: `a::T`).
fn block_fields(text: &str, opener: &str, end: &str) -> Vec<String> {
    let start = text.find(opener).unwrap_or_else(|| panic!("no {opener}"));
    text[start + opener.len()..]
        .lines()
        .map(str::trim)
        .take_while(|l| *l != end)
        .filter(|l| !l.is_empty())
        .flat_map(|l| {
            let names = match l.split_once("::") {
                Some((kind, names)) if kind.contains('(') => names,
                Some((name, _)) => name,
                None => panic!("not a field: {l}"),
            };
            names.split(',').map(|n| n.trim().to_string()).collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn fortran_and_julia_copies_of_the_structs_match() {
    for (fortran, rust) in [
        ("type, bind(c) :: vfmm_options", "pub struct VfmmOptions {"),
        ("type, bind(c) :: vfmm_stats", "pub struct VfmmStats {"),
    ] {
        assert_eq!(
            block_fields(FORTRAN, fortran, "end type"),
            fields(SOURCE, rust),
            "{fortran}"
        );
    }
    assert_eq!(
        block_fields(JULIA, "struct VfmmOptions", "end"),
        fields(SOURCE, "pub struct VfmmOptions {"),
        "ring.jl"
    );
}
