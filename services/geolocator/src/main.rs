use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("geolocator", |node, config| {
        trackdrop_geolocator::run(node, &config)
    })
}
