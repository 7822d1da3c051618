use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("planner", |node, config| {
        trackdrop_planner::run(node, &config)
    })
}
