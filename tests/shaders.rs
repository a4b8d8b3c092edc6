//! Every WGSL module pantilt builds is parsed and validated with naga, all in one test that
//! reports every failure with its source location; every struct the host shares with WGSL has
//! the same field offsets and size on both sides (naga's layouter against `offset_of!`); and
//! the generated prelude's numbers are bit for bit the Rust constants.

use crate::common;

use crate::common::cpu;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        cpu(
            "every_shader_parses_and_validates",
            every_shader_parses_and_validates,
        ),
        cpu(
            "wgsl_structs_have_the_host_layout",
            wgsl_structs_have_the_host_layout,
        ),
        cpu(
            "the_prelude_holds_the_kernel_constants",
            the_prelude_holds_the_kernel_constants,
        ),
    ]
}

/// Every module, with the hardware-pipeline rasterizer of the raster_choice bench (which CI
/// only builds).
fn modules() -> Vec<(&'static str, String)> {
    let mut modules = pantilt::hooks::shaders::all();
    modules.push((
        "raster_hw (bench)",
        format!(
            "{}\n{}",
            pantilt::hooks::shaders::render_library(),
            include_str!("../benches/raster_hw.wgsl")
        ),
    ));
    modules
}

fn every_shader_parses_and_validates() {
    let mut failures = Vec::new();
    let modules = modules();
    assert!(modules.len() >= 4);
    for (name, source) in modules {
        let module = match naga::front::wgsl::parse_str(&source) {
            Ok(m) => m,
            Err(e) => {
                failures.push(format!("{name}: {}", e.emit_to_string(&source)));
                continue;
            }
        };
        let mut validator = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        );
        if let Err(e) = validator.validate(&module) {
            failures.push(format!("{name}: {}", e.emit_to_string(&source)));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

fn wgsl_structs_have_the_host_layout() {
    // The render module holds every shared struct but the packed-record layout.
    let sources = [
        pantilt::hooks::shaders::depth(),
        pantilt::hooks::shaders::transform_packed(),
    ];
    let mut checked = Vec::new();
    for source in &sources {
        let module = naga::front::wgsl::parse_str(source).unwrap();
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        for host in pantilt::hooks::host_layouts() {
            let Some((handle, ty)) = module
                .types
                .iter()
                .find(|(_, t)| t.name.as_deref() == Some(host.name))
            else {
                continue;
            };
            let naga::TypeInner::Struct { members, span } = &ty.inner else {
                panic!("{} is not a struct", host.name)
            };
            assert_eq!(
                (*span as usize, layouter[handle].size as usize),
                (host.size, host.size),
                "{}: WGSL size {span}, Rust size {}",
                host.name,
                host.size
            );
            let wgsl: Vec<(&str, usize)> = members
                .iter()
                .map(|m| (m.name.as_deref().unwrap(), m.offset as usize))
                .collect();
            assert_eq!(
                wgsl, host.fields,
                "{}: WGSL fields vs Rust fields",
                host.name
            );
            checked.push(host.name);
        }
    }
    for host in pantilt::hooks::host_layouts() {
        assert!(checked.contains(&host.name), "no WGSL struct {}", host.name);
    }
}

fn the_prelude_holds_the_kernel_constants() {
    use naga::{Expression, Literal};
    let module = naga::front::wgsl::parse_str(&pantilt::hooks::shaders::library()).unwrap();
    let value = |name: &str| {
        let (_, c) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no constant {name}"));
        module.global_expressions[c.init].clone()
    };
    let f32_of = |name: &str| match value(name) {
        Expression::Literal(Literal::F32(v)) => v,
        other => panic!("{name} is {other:?}"),
    };
    for (prefix, coeffs) in [("SIN", pantilt::hooks::SIN), ("COS", pantilt::hooks::COS)] {
        for (i, c) in coeffs.iter().enumerate() {
            let name = format!("{prefix}{i}");
            assert_eq!(f32_of(&name).to_bits(), c.to_bits(), "{name}");
        }
    }
    assert!(matches!(
        value("WORKGROUP_SIZE"),
        Expression::Literal(Literal::U32(pantilt::hooks::WORKGROUP_SIZE))
    ));
    // No shader file writes a number the prelude owns: everything after the prelude (which
    // every module starts with) is checked; a module that does not start with it fails.
    let prelude = pantilt::hooks::wgsl_prelude();
    for (name, source) in modules() {
        let body = source
            .strip_prefix(prelude.as_str())
            .unwrap_or_else(|| panic!("{name} does not start with the generated prelude"));
        assert!(
            body.len() > 1000,
            "{name}: {} bytes after the prelude",
            body.len()
        );
        assert!(!body.contains("256"), "{name} writes 256 itself");
        for c in pantilt::hooks::SIN.iter().chain(&pantilt::hooks::COS) {
            assert!(!body.contains(&format!("{c}")), "{name} writes {c} itself");
        }
        // Reason codes come from the prelude too: no `select(1u..5u, ...)` by hand.
        for code in 1..=5 {
            assert!(
                !body.contains(&format!("select({code}u")),
                "{name} writes the reason code {code} itself"
            );
        }
    }
}
