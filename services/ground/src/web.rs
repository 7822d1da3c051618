//! The dashboard's HTTP side: the page (embedded, no CDN), the snapshot pushed over a WebSocket
//! five times a second, and the two commands, which the station signs with the operator's key.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use trackdrop_messages::OperatorAction;

use crate::operator::Operator;
use crate::snapshot::Snapshot;

const INDEX: &str = include_str!("index.html");
const PUSH_PERIOD: Duration = Duration::from_millis(200);
/// An abort is valid briefly: it takes effect at once, and a recorded one is useless later.
const ABORT_VALID_S: f64 = 10.0;

#[derive(Clone)]
pub struct App {
    pub snapshot: Arc<Mutex<Snapshot>>,
    pub operator: Arc<Mutex<Option<Operator>>>,
    pub authorize_s: f64,
}

pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route("/ws", get(push))
        .route("/api/snapshot", get(snapshot))
        .route("/thumbnail.jpg", get(thumbnail))
        .route("/api/authorize", post(authorize))
        .route("/api/abort", post(abort))
        .with_state(app)
}

/// The snapshot (its JPEG is shared, not copied, and not serialised: the page fetches it).
fn current(app: &App) -> Snapshot {
    app.snapshot
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .clone()
}

async fn snapshot(State(app): State<App>) -> Json<Snapshot> {
    Json(current(&app))
}

async fn thumbnail(State(app): State<App>) -> Response {
    let jpeg = current(&app).thumbnail_jpeg;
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

async fn push(ws: WebSocketUpgrade, State(app): State<App>) -> Response {
    ws.on_upgrade(move |socket| stream(socket, app))
}

async fn stream(mut socket: WebSocket, app: App) {
    let mut tick = tokio::time::interval(PUSH_PERIOD);
    loop {
        tick.tick().await;
        let Ok(text) = serde_json::to_string(&current(&app)) else {
            return;
        };
        if socket.send(Message::Text(text.into())).await.is_err() {
            return; // the page went away
        }
    }
}

#[derive(Debug, Deserialize)]
pub struct AuthorizeRequest {
    /// The track to authorize; absent: the vehicle's current primary target.
    pub track_id: Option<u32>,
}

#[derive(Debug, Serialize)]
pub struct CommandReply {
    pub ok: bool,
    pub message: String,
}

fn reply(status: StatusCode, ok: bool, message: String) -> Response {
    (status, Json(CommandReply { ok, message })).into_response()
}

/// Signs and sends one command, and notes the outcome for the page.
async fn command(app: App, action: OperatorAction, track_id: u32, valid_s: f64) -> Response {
    let operator = app.operator.clone();
    let sent = tokio::task::spawn_blocking(move || {
        let mut operator = operator.lock().unwrap_or_else(|e| e.into_inner());
        match operator.as_mut() {
            None => Err("this station has no operator key (start it with --key)".to_owned()),
            Some(op) => op
                .send(action, track_id, valid_s)
                .map_err(|e| format!("not sent: {e}")),
        }
    })
    .await
    .unwrap_or_else(|e| Err(format!("not sent: {e}")));
    let (status, ok, message) = match sent {
        Ok(c) if action == OperatorAction::Abort => (
            StatusCode::OK,
            true,
            format!("abort sent (nonce {})", c.nonce),
        ),
        Ok(c) => (
            StatusCode::OK,
            true,
            format!(
                "authorization sent for track {track_id}, valid {valid_s:.0} s (nonce {})",
                c.nonce
            ),
        ),
        Err(e) => (StatusCode::FORBIDDEN, false, e),
    };
    tracing::warn!(?action, track_id, ok, "{message}");
    app.snapshot
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .operator = Some(message.clone());
    reply(status, ok, message)
}

async fn authorize(State(app): State<App>, Json(request): Json<AuthorizeRequest>) -> Response {
    let primary = current(&app).target.map(|t| t.id);
    let Some(track_id) = request.track_id.or(primary) else {
        return reply(
            StatusCode::CONFLICT,
            false,
            "no target to authorize: the vehicle has no primary track".into(),
        );
    };
    let valid_s = app.authorize_s;
    command(app, OperatorAction::Authorize, track_id, valid_s).await
}

async fn abort(State(app): State<App>) -> Response {
    command(app, OperatorAction::Abort, 0, ABORT_VALID_S).await
}
