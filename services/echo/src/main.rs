use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("echo", |node, config| trackdrop_echo::run(node, &config))
}
