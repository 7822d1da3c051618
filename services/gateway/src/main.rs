use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("gateway", |node, config| {
        trackdrop_gateway::run(node, &config)
    })
}
