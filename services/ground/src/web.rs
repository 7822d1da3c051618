//! The dashboard's HTTP side: the page (embedded, no CDN), a vehicle's snapshot pushed over a
//! WebSocket five times a second, the fleet's summary, and the two commands, which the station
//! signs with the operator's key for that vehicle. Every route takes `?vehicle=NAME` (absent:
//! the first vehicle of the station).

use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::StatusCode;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use trackdrop_messages::OperatorAction;

use crate::snapshot::{Link, Snapshot};
use crate::Vehicle;

const INDEX: &str = include_str!("index.html");
const PUSH_PERIOD: Duration = Duration::from_millis(200);
/// An abort is valid briefly: it takes effect at once, and a recorded one is useless later.
const ABORT_VALID_S: f64 = 10.0;

#[derive(Clone)]
pub struct App {
    pub vehicles: Arc<Vec<Arc<Vehicle>>>,
    pub authorize_s: f64,
}

#[derive(Debug, Default, Deserialize)]
pub struct Pick {
    pub vehicle: Option<String>,
}

impl App {
    fn vehicle(&self, pick: &Pick) -> Result<Arc<Vehicle>, Response> {
        let found = match &pick.vehicle {
            None => self.vehicles.first(),
            Some(name) => self.vehicles.iter().find(|v| &v.name == name),
        };
        found.cloned().ok_or_else(|| {
            let known: Vec<&str> = self.vehicles.iter().map(|v| v.name.as_str()).collect();
            reply(
                StatusCode::NOT_FOUND,
                false,
                format!(
                    "this station follows no vehicle `{}` (it follows {})",
                    pick.vehicle.as_deref().unwrap_or_default(),
                    known.join(", ")
                ),
            )
        })
    }
}

pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/ws", get(push))
        .route("/api/snapshot", get(snapshot))
        .route("/api/vehicles", get(fleet))
        .route("/thumbnail.jpg", get(thumbnail))
        .route("/api/authorize", post(authorize))
        .route("/api/abort", post(abort))
        .with_state(app)
}

/// The snapshot (its JPEG is shared, not copied, and not serialised: the page fetches it).
fn current(vehicle: &Vehicle) -> Snapshot {
    vehicle.snapshot().clone()
}

async fn snapshot(State(app): State<App>, Query(pick): Query<Pick>) -> Response {
    match app.vehicle(&pick) {
        Ok(vehicle) => Json(current(&vehicle)).into_response(),
        Err(refused) => refused,
    }
}

/// One line of the fleet: enough to choose a vehicle and see which needs attention.
#[derive(Debug, Serialize)]
pub struct FleetEntry {
    pub name: String,
    pub endpoints: String,
    pub link: Link,
    pub latest_ns: u64,
    pub planner_state: Option<String>,
    pub refusal: Option<String>,
    pub can_command: bool,
    /// Seconds since the station last heard from the vehicle; `None` before anything came.
    pub silent_s: Option<f64>,
}

async fn fleet(State(app): State<App>) -> Json<Vec<FleetEntry>> {
    let entries = app.vehicles.iter().map(|v| {
        let s = v.snapshot();
        FleetEntry {
            name: v.name.clone(),
            endpoints: s.endpoints.clone(),
            link: s.link.clone(),
            latest_ns: s.latest_ns,
            planner_state: s.plan.as_ref().map(|p| p.state.clone()),
            refusal: s.plan.as_ref().map(|p| p.refusal.clone()),
            can_command: v.has_key,
            silent_s: v.silent_s(),
        }
    });
    Json(entries.collect())
}

async fn thumbnail(State(app): State<App>, Query(pick): Query<Pick>) -> Response {
    let vehicle = match app.vehicle(&pick) {
        Ok(vehicle) => vehicle,
        Err(refused) => return refused,
    };
    let jpeg = vehicle.snapshot().thumbnail_jpeg.clone();
    if jpeg.is_empty() {
        return (StatusCode::NOT_FOUND, "no thumbnail yet").into_response();
    }
    (
        [
            (axum::http::header::CONTENT_TYPE, "image/jpeg"),
            (axum::http::header::CACHE_CONTROL, "no-store"),
        ],
        jpeg.as_ref().clone(),
    )
        .into_response()
}

async fn push(ws: WebSocketUpgrade, State(app): State<App>, Query(pick): Query<Pick>) -> Response {
    match app.vehicle(&pick) {
        Ok(vehicle) => ws.on_upgrade(move |socket| stream(socket, vehicle)),
        Err(refused) => refused,
    }
}

async fn stream(mut socket: WebSocket, vehicle: Arc<Vehicle>) {
    let mut tick = tokio::time::interval(PUSH_PERIOD);
    loop {
        tick.tick().await;
        let Ok(text) = serde_json::to_string(&current(&vehicle)) else {
            return;
        };
        if socket.send(Message::Text(text.into())).await.is_err() {
            return; // the page went away
        }
    }
}

#[derive(Debug, Deserialize)]
pub struct AuthorizeRequest {
    #[serde(default)]
    pub vehicle: Option<String>,
    /// The track to authorize; absent: the vehicle's current primary target.
    pub track_id: Option<u32>,
}

#[derive(Debug, Default, Deserialize)]
pub struct AbortRequest {
    /// Absent: the station's first vehicle.
    #[serde(default)]
    pub vehicle: Option<String>,
    /// Abort every vehicle this station can command.
    #[serde(default)]
    pub all: bool,
}

#[derive(Debug, Serialize)]
pub struct CommandReply {
    pub ok: bool,
    pub message: String,
}

fn reply(status: StatusCode, ok: bool, message: String) -> Response {
    (status, Json(CommandReply { ok, message })).into_response()
}

/// How long a vehicle may be silent before a command to it is reported as unconfirmed: it
/// publishes its health twice a second, so two seconds of nothing is a link in trouble.
const SILENT_AFTER_S: f64 = 2.0;

/// What came of one command: whether it went out, and what the operator should read.
struct Outcome {
    status: StatusCode,
    ok: bool,
    message: String,
}

/// Signs and publishes one command to one vehicle, and notes the outcome on its page. Zenoh
/// publishing does not wait for the vehicle: a vehicle the station has not heard from lately
/// gets its command, and the operator is told that it may not arrive.
async fn send(
    vehicle: Arc<Vehicle>,
    action: OperatorAction,
    track_id: u32,
    valid_s: f64,
) -> Outcome {
    let signer = vehicle.clone();
    let sent = tokio::task::spawn_blocking(move || {
        let mut operator = signer.operator.lock().unwrap_or_else(|e| e.into_inner());
        match operator.as_mut() {
            Some(op) => op
                .send(action, track_id, valid_s)
                .map_err(|e| format!("not sent: {e}")),
            None if signer.has_key => {
                Err(format!("not sent: vehicle `{}` is not connected", signer.name))
            }
            None => Err(format!(
                "this station has no operator key for `{}` (start it with --key, or `key` in the station file)",
                signer.name
            )),
        }
    })
    .await
    .unwrap_or_else(|e| Err(format!("not sent: {e}")));
    let silent_s = vehicle.silent_s();
    let caveat = match silent_s {
        Some(s) if s > SILENT_AFTER_S => format!(
            "; nothing heard from `{}` for {s:.0} s, so it may not arrive",
            vehicle.name
        ),
        _ => String::new(),
    };
    let outcome = match sent {
        Ok(c) if action == OperatorAction::Abort => Outcome {
            status: StatusCode::OK,
            ok: caveat.is_empty(),
            message: format!("abort sent (nonce {}){caveat}", c.nonce),
        },
        Ok(c) => Outcome {
            status: StatusCode::OK,
            ok: caveat.is_empty(),
            message: format!(
                "authorization sent for track {track_id}, valid {valid_s:.0} s (nonce {}){caveat}",
                c.nonce
            ),
        },
        Err(e) => Outcome {
            status: StatusCode::FORBIDDEN,
            ok: false,
            message: e,
        },
    };
    tracing::warn!(vehicle = %vehicle.name, ?action, track_id, ok = outcome.ok, "{}", outcome.message);
    vehicle.snapshot().operator = Some(outcome.message.clone());
    outcome
}

async fn command(
    vehicle: Arc<Vehicle>,
    action: OperatorAction,
    track_id: u32,
    valid_s: f64,
) -> Response {
    let o = send(vehicle, action, track_id, valid_s).await;
    reply(o.status, o.ok, o.message)
}

async fn authorize(State(app): State<App>, Json(request): Json<AuthorizeRequest>) -> Response {
    let vehicle = match app.vehicle(&Pick {
        vehicle: request.vehicle,
    }) {
        Ok(vehicle) => vehicle,
        Err(refused) => return refused,
    };
    let primary = vehicle.snapshot().target.as_ref().map(|t| t.id);
    let Some(track_id) = request.track_id.or(primary) else {
        return reply(
            StatusCode::CONFLICT,
            false,
            "no target to authorize: the vehicle has no primary track".into(),
        );
    };
    command(
        vehicle,
        OperatorAction::Authorize,
        track_id,
        app.authorize_s,
    )
    .await
}

/// An empty body (whatever its content type) is the default request: `curl -X POST` aborts.
pub fn abort_request(body: &[u8]) -> Result<AbortRequest, serde_json::Error> {
    if body.iter().all(u8::is_ascii_whitespace) {
        return Ok(AbortRequest::default());
    }
    serde_json::from_slice(body)
}

/// An empty body aborts the first vehicle, as the one-vehicle page always did; a body that is
/// not an abort request is refused in JSON like every other answer, so the page can show it.
async fn abort(State(app): State<App>, body: axum::body::Bytes) -> Response {
    let request = match abort_request(&body) {
        Ok(request) => request,
        Err(e) => {
            let refused = format!("not an abort request: {e}");
            return reply(StatusCode::BAD_REQUEST, false, refused);
        }
    };
    if !request.all {
        return match app.vehicle(&Pick {
            vehicle: request.vehicle,
        }) {
            Ok(vehicle) => command(vehicle, OperatorAction::Abort, 0, ABORT_VALID_S).await,
            Err(refused) => refused,
        };
    }
    // Every vehicle this station can command; the ones it only watches are not its to abort.
    let mut messages = Vec::new();
    let mut all_ok = true;
    for vehicle in app.vehicles.iter().filter(|v| v.has_key) {
        let o = send(vehicle.clone(), OperatorAction::Abort, 0, ABORT_VALID_S).await;
        all_ok &= o.ok;
        messages.push(if o.status == StatusCode::OK {
            format!("{}: {}", vehicle.name, o.message)
        } else {
            let reason = o.message.strip_prefix("not sent: ").unwrap_or(&o.message);
            format!("{}: NOT sent: {reason}", vehicle.name)
        });
    }
    if messages.is_empty() {
        return reply(
            StatusCode::FORBIDDEN,
            false,
            "this station has no operator key for any vehicle".into(),
        );
    }
    let status = if all_ok {
        StatusCode::OK
    } else {
        StatusCode::BAD_GATEWAY
    };
    reply(status, all_ok, messages.join("; "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn any_empty_body_aborts_the_first_vehicle_and_a_bad_one_is_named() {
        for empty in [&b""[..], b"  \n"] {
            let request = abort_request(empty).unwrap();
            assert!(!request.all && request.vehicle.is_none());
        }
        let all = abort_request(br#"{"all": true}"#).unwrap();
        assert!(all.all);
        let one = abort_request(br#"{"vehicle": "uav2"}"#).unwrap();
        assert_eq!(one.vehicle.as_deref(), Some("uav2"));
        let bad = abort_request(b"abort!").unwrap_err();
        assert!(bad.is_syntax(), "{bad}");
    }
}
