//! Every WGSL module pantilt builds is parsed and validated with naga, all in one test that
//! reports every failure with its source location.

#[test]
fn every_shader_parses_and_validates() {
    let mut failures = Vec::new();
    let mut modules = pantilt::gpu::shaders::all();
    assert!(!modules.is_empty());
    // The hardware-pipeline rasterizer of the raster_choice bench, which CI only builds.
    modules.push((
        "raster_hw (bench)",
        format!(
            "{}\n{}",
            pantilt::gpu::shaders::render_library(),
            include_str!("../benches/raster_hw.wgsl")
        ),
    ));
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
