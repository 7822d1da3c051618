//! Foxglove live: the station serves Foxglove's WebSocket protocol (the `foxglove` SDK's
//! server), so that Foxglove opens a vehicle as it opens a robot. For each vehicle it follows,
//! under `/<vehicle>/`: every topic the vehicle routes, as JSON with the JSON Schema generated
//! from its type (`trackdrop-schema`), and what Foxglove draws of them in its well-known
//! schemas (`trackdrop-view`: the map's locations, the frame tree, the scene, the camera).

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use trackdrop_bus::zenoh::{Answer, Asked, ZenohBus};
use trackdrop_messages::{wire, Message};
use trackdrop_view::{Shown, VehicleSetup, View};

use crate::GroundError;

/// The server and the channels it has advertised, one per topic, made on first use.
pub struct Live {
    context: Arc<Context>,
    channels: Mutex<HashMap<String, Arc<RawChannel>>>,
    /// Each message type's JSON Schema, by its name in the wire schema.
    json_schemas: &'static BTreeMap<String, String>,
    pub address: SocketAddr,
    _server: WebSocketServerHandle,
}

impl Live {
    /// Listens on `listen` (port 0: any free one; [`Live::address`] says which).
    pub async fn start(listen: SocketAddr) -> Result<Arc<Self>, GroundError> {
        let schema =
            trackdrop_schema::rendered().map_err(|e| GroundError::Foxglove(e.to_string()))?;
        let context = Context::new();
        let server = context
            .websocket_server()
            .name("trackdrop ground station")
            .bind(listen.ip().to_string(), listen.port())
            .start()
            .await
            .map_err(|e| GroundError::Foxglove(format!("cannot listen on {listen}: {e}")))?;
        let address = SocketAddr::new(listen.ip(), server.port());
        Ok(Arc::new(Self {
            context,
            channels: Mutex::new(HashMap::new()),
            json_schemas: &schema.json_schemas,
            address,
            _server: server,
        }))
    }

    /// The side of the server for one vehicle: its topics under `/<name>/`.
    pub fn vehicle(self: &Arc<Self>, name: &str) -> LiveVehicle {
        LiveVehicle {
            live: self.clone(),
            prefix: format!("/{name}/"),
            view: View::default(),
            configured: false,
            asked: None,
            pending: None,
        }
    }

    fn channel(
        &self,
        topic: &str,
        make: impl FnOnce() -> (Schema, &'static str),
    ) -> Option<Arc<RawChannel>> {
        let mut channels = self.channels.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(channel) = channels.get(topic) {
            return Some(channel.clone());
        }
        let (schema, encoding) = make();
        match self
            .context
            .channel_builder(topic)
            .message_encoding(encoding)
            .schema(schema)
            .build_raw()
        {
            Ok(channel) => {
                channels.insert(topic.to_owned(), channel.clone());
                Some(channel)
            }
            Err(e) => {
                tracing::warn!(topic, error = %e, "no Foxglove channel");
                None
            }
        }
    }
}

/// What one vehicle shows live.
pub struct LiveVehicle {
    live: Arc<Live>,
    prefix: String,
    view: View,
    /// Whether the view has had the vehicle's setup, when it was last asked for, and the
    /// question still on its way.
    configured: bool,
    asked: Option<Instant>,
    pending: Option<Asked>,
}

impl LiveVehicle {
    /// Asks the vehicle's gateway what it says of its configs (the geofence, the camera):
    /// every 2 s until it answers (it may start after the router the station reached), and
    /// every 30 s after, so that a vehicle restarted on another deploy is drawn with its own.
    /// Never waits for the answer, which a later call picks up: the station's loop goes on.
    /// Until the first answer the vehicle is drawn without them; a changed one starts the view
    /// afresh.
    pub fn ask_setup(&mut self, bus: &ZenohBus) {
        if let Some(pending) = &self.pending {
            match pending.answer() {
                Answer::Waiting => return,
                Answer::Answered(json) => self.configure(&json),
                Answer::Unanswered => {
                    tracing::debug!(prefix = %self.prefix, "no geofence nor camera yet");
                }
            }
            self.pending = None;
        }
        let now = Instant::now();
        let every = Duration::from_secs(if self.configured { 30 } else { 2 });
        if self.asked.is_some_and(|at| now - at < every) {
            return;
        }
        self.asked = Some(now);
        match bus.ask(trackdrop_view::SETUP_KEY, Duration::from_millis(500)) {
            Ok(asked) => self.pending = Some(asked),
            Err(e) => tracing::debug!(prefix = %self.prefix, error = %e, "cannot ask the setup"),
        }
    }

    fn configure(&mut self, json: &[u8]) {
        match serde_json::from_slice::<VehicleSetup>(json) {
            Ok(setup) => {
                if !self.configured || *self.view.setup() != setup {
                    self.view = View::of(&setup);
                }
                self.configured = true;
            }
            Err(e) => {
                tracing::warn!(prefix = %self.prefix, error = %e, "a setup that does not read")
            }
        }
    }

    /// One message the vehicle routed on `topic`, and what the view draws of it, stamped now.
    pub fn message<M: Message>(&mut self, topic: &str, message: &M) {
        let now = trackdrop_runtime::unix_ns();
        let meta = PartialMetadata::with_log_time(now);
        let name = wire::schema_name(M::TYPE_NAME);
        let own = self.live.channel(&format!("{}{topic}", self.prefix), || {
            let json = self
                .live
                .json_schemas
                .get(name)
                .cloned()
                .unwrap_or_default();
            (
                Schema::new(M::TYPE_NAME, "jsonschema", json.into_bytes()),
                "json",
            )
        });
        // Nobody watching: nothing to encode.
        if let Some(channel) = own.filter(|c| c.has_sinks()) {
            if let Ok(json) = serde_json::to_vec(message) {
                channel.log_with_meta(&json, meta);
            }
        }
        for update in self.view.take(message, now) {
            let topic = format!("{}{}", self.prefix, update.topic);
            let shown = &update.shown;
            let channel = self
                .live
                .channel(&topic, || (Shown::schema(shown), "protobuf"));
            if let Some(channel) = channel.filter(|c| c.has_sinks()) {
                channel.log_with_meta(&shown.encode(), meta);
            }
        }
    }
}
