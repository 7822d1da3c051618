use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("ticker", |node, config| {
        trackdrop_ticker::run(node, &config).map(drop)
    })
}
