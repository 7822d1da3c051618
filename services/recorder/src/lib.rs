//! The recorder service: every message topic (or the configured ones) and the camera frames
//! into MCAP logs in `dir`, flushed every `flush_s` and rotated by size or age, so a crash
//! loses at most the last `flush_s` and no file grows without bound. Beside trackdrop's own
//! channels each log holds what Foxglove draws of them (`trackdrop-view`: the map's locations,
//! the frame tree, the scene), and opens with what flew (`flight`).

mod file_name;

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use serde::{Deserialize, Serialize};
use trackdrop_bus::{drain, FrameSubscriber, OpenError, Subscriber, Transport};
use trackdrop_messages::{
    topics, visit_topic, Message, ServiceState, Topic, TopicVisitor, MESSAGE_TOPIC_NAMES,
};
use trackdrop_record::{frame_jpeg, ChannelSchema, LogWriter, RecordError};
use trackdrop_runtime::{
    require, require_non_negative, require_positive, unix_ns, Invalid, RunError, ServiceConfig,
    ServiceNode, SharedCounters,
};
use trackdrop_supervision::flight::Flight;
use trackdrop_view::View;

pub use file_name::log_name;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// Where the logs go (created if missing).
    pub dir: PathBuf,
    /// Message topics to record; empty records every one.
    pub topics: Vec<String>,
    /// Every frame's header is recorded; every `image_every`-th frame also as JPEG (0: none).
    pub image_every: u32,
    pub jpeg_quality: i32,
    pub chunk_kib: u64,
    pub flush_s: f64,
    /// A new file after this many MiB (0: never).
    pub rotate_mib: u64,
    /// A new file after this many seconds (0: never).
    pub rotate_s: f64,
    /// How often the subscriptions are drained.
    pub poll_hz: f64,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            dir: "log".into(),
            topics: Vec::new(),
            image_every: 3,
            jpeg_quality: 75,
            chunk_kib: 1024,
            flush_s: 1.0,
            rotate_mib: 1024,
            rotate_s: 0.0,
            poll_hz: 200.0,
        }
    }
}

impl ServiceConfig for RecorderConfig {
    fn resolve(&mut self, base: &std::path::Path) {
        self.dir = base.join(&self.dir);
    }

    fn validate(&self) -> Result<(), Invalid> {
        require_positive(&[
            ("flush_s", self.flush_s),
            ("poll_hz", self.poll_hz),
            ("chunk_kib", self.chunk_kib as f64),
        ])?;
        // 0: never rotate.
        require_non_negative(&[("rotate_s", self.rotate_s)])?;
        require(
            (1..=100).contains(&self.jpeg_quality),
            "jpeg_quality",
            self.jpeg_quality,
            "is outside 1..100",
        )?;
        self.topics.iter().try_for_each(|name| {
            require(
                MESSAGE_TOPIC_NAMES.contains(&name.as_str()),
                "topics",
                name,
                &format!("is not a topic; known: {}", MESSAGE_TOPIC_NAMES.join(", ")),
            )
        })
    }
}

type Log = LogWriter<BufWriter<File>>;

/// One subscription whose messages go into the log, with what the view draws of them.
trait Tap {
    fn drain(
        &mut self,
        log: &mut Log,
        view: &mut View,
        counters: &SharedCounters,
    ) -> Result<(), RunError>;
}

struct TapOf<S> {
    name: &'static str,
    subscriber: S,
}

impl<M: Message, S: Subscriber<M>> Tap for (TapOf<S>, std::marker::PhantomData<M>) {
    fn drain(
        &mut self,
        log: &mut Log,
        view: &mut View,
        counters: &SharedCounters,
    ) -> Result<(), RunError> {
        let name = self.0.name;
        let record = |message: M| {
            counters.received();
            let now = unix_ns();
            log.message(name, now, &message).map_err(failed)?;
            for update in view.take(&message, now) {
                // Built for a channel's first message only: a descriptor set is kilobytes.
                let schema = (!log.has_channel(update.topic)).then(|| update.shown.schema());
                let channel = schema.as_ref().map(|schema| ChannelSchema {
                    name: &schema.name,
                    encoding: &schema.encoding,
                    data: &schema.data,
                    message_encoding: "protobuf",
                });
                let published = message.header().stamp_ns;
                log.foreign(
                    update.topic,
                    channel.as_ref(),
                    now,
                    published,
                    &update.shown.encode(),
                )
                .map_err(failed)?;
            }
            Ok(())
        };
        drain(&mut self.0.subscriber, record, |e| counters.reject(e)).map(|_| ())
    }
}

struct Subscribe<'a, T>(&'a T);

impl<T: Transport> TopicVisitor for Subscribe<'_, T> {
    type Output = Result<Box<dyn Tap>, OpenError>;
    fn visit<M: Message>(self, topic: Topic<M>) -> Self::Output {
        let subscriber = self.0.subscriber(topic)?;
        Ok(Box::new((
            TapOf {
                name: topic.name(),
                subscriber,
            },
            std::marker::PhantomData::<M>,
        )))
    }
}

fn failed(e: RecordError) -> RunError {
    RunError::Failed(format!("cannot write the log: {e}"))
}

/// The open log file and when it must be flushed or replaced.
struct Rotating {
    log: Option<Log>,
    path: PathBuf,
    index: u32,
    opened: std::time::Instant,
    last_flush: std::time::Instant,
}

impl Rotating {
    fn open(
        dir: &Path,
        vehicle: &str,
        index: u32,
        chunk_bytes: u64,
        flight: &Flight,
    ) -> Result<Self, RunError> {
        let path = dir.join(log_name(vehicle, SystemTime::now(), index));
        let mut log = LogWriter::create(&path, chunk_bytes)
            .map_err(|e| RunError::Unavailable(e.to_string()))?;
        // Every file says what flew, so that any one of a rotated flight stands alone.
        for (name, keys) in &flight.records {
            log.metadata(name, keys.clone()).map_err(failed)?;
        }
        tracing::info!(path = %path.display(), "recording");
        Ok(Self {
            log: Some(log),
            path,
            index,
            opened: std::time::Instant::now(),
            last_flush: std::time::Instant::now(),
        })
    }

    fn log(&mut self) -> &mut Log {
        self.log.as_mut().expect("open until closed")
    }

    fn close(&mut self) -> Result<(), RunError> {
        if let Some(log) = self.log.take() {
            log.finish().map_err(failed)?;
            tracing::info!(path = %self.path.display(), "log closed");
        }
        Ok(())
    }
}

pub fn run<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &RecorderConfig,
) -> Result<(), RunError> {
    std::fs::create_dir_all(&config.dir).map_err(|e| {
        RunError::Unavailable(format!("cannot create {}: {e}", config.dir.display()))
    })?;
    let names: Vec<&str> = if config.topics.is_empty() {
        MESSAGE_TOPIC_NAMES.to_vec()
    } else {
        config.topics.iter().map(String::as_str).collect()
    };
    let mut taps = names
        .iter()
        .map(|name| {
            visit_topic(name, Subscribe(node.bus()))
                .map_err(|e| RunError::Failed(e.to_string()))?
                .map_err(RunError::from)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut frames = node.bus().frame_subscriber(topics::CAMERA_FRAME)?;
    let chunk_bytes = config.chunk_kib * 1024;
    let vehicle = node.vehicle().to_owned();
    let flight = Flight::read();
    let mut view = View::of(&flight.setup);
    let mut file = Rotating::open(&config.dir, &vehicle, 0, chunk_bytes, &flight)?;
    let period = Duration::from_secs_f64(1.0 / config.poll_hz);
    let mut frame_count = 0u64;
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        let counters = node.counters().clone();
        for tap in &mut taps {
            tap.drain(file.log(), &mut view, &counters)?;
        }
        loop {
            let log = file.log();
            let result = frames.try_recv_with(|header, pixels| -> Result<(), RunError> {
                log.frame(unix_ns(), header).map_err(failed)?;
                if config.image_every > 0 && frame_count % u64::from(config.image_every) == 0 {
                    let jpeg = frame_jpeg(header, pixels, config.jpeg_quality, None)
                        .map_err(|e| RunError::Failed(format!("JPEG: {e}")))?;
                    log.jpeg(unix_ns(), header.header.stamp_ns, &jpeg.bytes)
                        .map_err(failed)?;
                }
                Ok(())
            });
            match result {
                Ok(Some(written)) => {
                    written?;
                    frame_count += 1;
                    counters.received();
                }
                Ok(None) => break,
                Err(e) if e.is_bad_message() => counters.reject(&e),
                Err(e) => return Err(e.into()),
            }
        }
        if file.last_flush.elapsed().as_secs_f64() >= config.flush_s {
            file.log().flush().map_err(failed)?;
            file.last_flush = std::time::Instant::now();
        }
        let too_big =
            config.rotate_mib > 0 && file.log().written_bytes() >= config.rotate_mib << 20;
        let too_old =
            config.rotate_s > 0.0 && file.opened.elapsed().as_secs_f64() >= config.rotate_s;
        if too_big || too_old {
            file.close()?;
            file = Rotating::open(&config.dir, &vehicle, file.index + 1, chunk_bytes, &flight)?;
        }
        node.keep_alive()?;
        node.wait(&[], period)?;
    }
    file.close()
}
