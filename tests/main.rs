//! The integration tests, one binary: each file beside this one holds a subject's tests and
//! hands them to the one harness below (`tests/common`: GPU tests reported as ignored where no
//! adapter exists, failures that name their seed). One binary links wgpu once, where one per
//! file linked it fifteen times. A test's name begins with its file's:
//! `cargo test --test suite register::` runs the registration tests.

mod common;

mod calibrate;
mod captures;
mod cli;
mod faults;
mod formats;
mod fuzz;
mod inputs;
mod live;
mod no_harm;
mod owner_columns;
mod register;
mod reliability;
mod render;
mod ros2_input;
mod schedules;
mod seed_equations;
mod sensors;
mod shaders;
mod site_files;
mod transform;
mod validity;

fn main() {
    let files = [
        calibrate::trials,
        captures::trials,
        cli::trials,
        faults::trials,
        formats::trials,
        fuzz::trials,
        inputs::trials,
        live::trials,
        no_harm::trials,
        owner_columns::trials,
        register::trials,
        reliability::trials,
        ros2_input::trials,
        render::trials,
        schedules::trials,
        seed_equations::trials,
        sensors::trials,
        shaders::trials,
        site_files::trials,
        transform::trials,
        validity::trials,
    ];
    common::main(files.iter().flat_map(|trials| trials()).collect());
}
