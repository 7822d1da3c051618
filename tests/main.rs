//! The integration tests, one binary: each module an area of the system, exercised over the
//! real bus, real processes and real MAVLink bytes; `common` holds the shared helpers. Tests
//! that start processes take `common::serial()` so that two of them never share the cores.

mod common;

mod actuate;
mod autopilot_bridge;
mod autopilot_peers;
mod bus_process;
mod camera;
mod chaos;
mod detector;
mod engagement;
mod fusion_cli;
mod gateway;
mod geometry;
mod ground_fleet;
mod ground_station;
mod hostile_input;
mod outside_tools;
mod perception_chain;
mod pipeline;
mod planner;
mod recorder;
mod replay;
mod sim_cli;
mod sim_service;
mod stand_in;
mod supervisor;
