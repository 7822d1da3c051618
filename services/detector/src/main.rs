use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("detector", |node, config| {
        trackdrop_detector::run(node, &config)
    })
}
