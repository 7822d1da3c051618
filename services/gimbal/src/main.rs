use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("gimbal", |node, config| {
        trackdrop_gimbal::run(node, &config)
    })
}
