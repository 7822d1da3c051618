//! Starting, signalling and reaping service processes.

use std::io;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};

use crate::policy::Exit;
use crate::ServiceSpec;

/// Why a service's program cannot be found, run, or accept its config.
#[derive(Debug, thiserror::Error)]
pub enum ChildError {
    #[error("binary {0} does not exist")]
    Missing(PathBuf),
    #[error(
        "binary `{binary}` is neither beside {beside} nor on PATH (build it with `cargo build \
         --workspace`)"
    )]
    NotFound { binary: PathBuf, beside: String },
    #[error("cannot run {binary}: {source}")]
    Run {
        binary: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The service's own `--check` refused its config: its last words and its exit.
    #[error("{last_words} ({status})")]
    Refused {
        last_words: String,
        status: ExitStatus,
    },
}

/// Finds a service's program: a path is taken as it is; a bare name is looked up beside the
/// running executable (where cargo puts every binary of the workspace), then on PATH.
pub fn resolve_binary(binary: &Path) -> Result<PathBuf, ChildError> {
    if binary.components().count() > 1 {
        return if binary.is_file() {
            Ok(binary.to_owned())
        } else {
            Err(ChildError::Missing(binary.to_owned()))
        };
    }
    let beside_us = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join(binary)));
    let on_path = std::env::var_os("PATH")
        .map(|paths| {
            std::env::split_paths(&paths)
                .map(|dir| dir.join(binary))
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    beside_us
        .into_iter()
        .chain(on_path)
        .find(|candidate| candidate.is_file())
        .ok_or_else(|| ChildError::NotFound {
            binary: binary.to_owned(),
            beside: std::env::current_exe()
                .map(|e| e.display().to_string())
                .unwrap_or_default(),
        })
}

/// Runs a service's own config check (`--check`), so that a deploy file is validated with every
/// service config it names before anything starts. The error holds the service's last words.
pub fn check_config(spec: &ServiceSpec, vehicle: &str) -> Result<(), ChildError> {
    let binary = resolve_binary(&spec.binary)?;
    let mut command = Command::new(binary);
    command.args(["--vehicle", vehicle, "--name", &spec.name, "--check"]);
    if let Some(config) = &spec.config {
        command.arg("--config").arg(config);
    }
    let output = command
        .stdin(Stdio::null())
        .output()
        .map_err(|source| ChildError::Run {
            binary: spec.binary.clone(),
            source,
        })?;
    if output.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&output.stderr);
    let last = stderr
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    Err(ChildError::Refused {
        last_words: last.trim().to_owned(),
        status: output.status,
    })
}

/// Starts one service. The child dies with the supervisor, even when the supervisor is
/// SIGKILLed (PR_SET_PDEATHSIG), and gets its own process group, so a Ctrl-C on the terminal
/// reaches only the supervisor, which then stops the services itself (SIGTERM, then SIGKILL).
pub fn spawn(spec: &ServiceSpec, binary: &Path, vehicle: &str) -> io::Result<std::process::Child> {
    let mut command = Command::new(binary);
    command
        .arg("--vehicle")
        .arg(vehicle)
        .arg("--name")
        .arg(&spec.name);
    if let Some(config) = &spec.config {
        command.arg("--config").arg(config);
    }
    command
        .args(&spec.args)
        .envs(&spec.env)
        .stdin(Stdio::null());
    // SAFETY: `getpid` runs before the fork; the closure runs between fork and exec and calls
    // only async-signal-safe functions (prctl, getppid, setpgid, _exit).
    let parent = unsafe { libc::getpid() };
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(io::Error::last_os_error());
            }
            // The supervisor may have died before prctl took effect: then nobody would kill us.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            if libc::setpgid(0, 0) != 0 {
                return Err(io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command.spawn()
}

pub fn signal(pid: u32, signal: i32) {
    // SAFETY: plain syscall; a pid that already exited yields ESRCH, which is fine here.
    unsafe {
        libc::kill(pid as libc::pid_t, signal);
    }
}

pub fn exit_of(status: ExitStatus) -> Exit {
    match (status.code(), status.signal()) {
        (Some(0), _) => Exit::Clean,
        (Some(code), _) => Exit::Code(code),
        (None, Some(signal)) => Exit::Signal(signal),
        (None, None) => Exit::Code(-1),
    }
}
