use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("fusion", |node, config| {
        trackdrop_fusion_service::run(node, &config)
    })
}
