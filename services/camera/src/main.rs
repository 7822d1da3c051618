use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("camera", |node, config| {
        trackdrop_camera::run(node, &config)
    })
}
