use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("autopilot", |node, config| {
        trackdrop_autopilot::run(node, &config)
    })
}
