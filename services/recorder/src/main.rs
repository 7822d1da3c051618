use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("recorder", |node, config| {
        trackdrop_recorder::run(node, &config)
    })
}
