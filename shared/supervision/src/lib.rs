//! Supervision: starts every service of a deploy file, watches exits and heartbeats, restarts
//! with backoff, publishes the health table and service events, and stops everything cleanly.
//!
//! The pure parts (the deploy-file schema in [`deploy`], the restart decisions in [`policy`])
//! are apart from the process handling in [`child`] and the loop in [`supervisor`].

pub mod child;
pub mod deploy;
pub mod flight;
mod liveness;
pub mod policy;
pub mod supervisor;

pub use deploy::{DeployFile, RestartPolicy, ServiceSpec, SupervisorSettings};
pub use supervisor::{supervise_main, SuperviseArgs, Supervisor};
