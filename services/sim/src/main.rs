use std::process::ExitCode;

fn main() -> ExitCode {
    trackdrop_runtime::ipc_service_main("sim", |node, config| {
        let summary = trackdrop_sim_service::run(node, &config)?;
        println!("{summary}");
        Ok(())
    })
}
