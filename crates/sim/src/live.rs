//! Live view: a run served over the Foxglove WebSocket protocol while it happens.
//!
//! [`LiveServer`] republishes every message the [`McapLogger`](crate::log::McapLogger)
//! writes, on channels with the file's topics, schemas and encodings, through the
//! `foxglove` crate's WebSocket server, so Foxglove or Lichtblick shows a run as it is
//! computed, with the same layout as a file. The server announces simulated time (the
//! protocol's `time` capability), so the viewer's clock, plots and transforms use the
//! same timestamps as in the file. While a client is connected the run is paced to
//! simulated time divided by `speed`; with nobody connected it runs at full speed.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use foxglove::websocket::Capability;
use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer,
    WebSocketServerHandle,
};
use thiserror::Error;

/// Default address of the live view, the Foxglove app's default WebSocket URL.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Why the live view could not start.
#[derive(Debug, Error)]
pub enum LiveError {
    /// The address is not `HOST:PORT`.
    #[error("live address {0:?}: expected HOST:PORT, e.g. {DEFAULT_ADDR}")]
    Address(String),
    /// The speed factor is not a positive finite number.
    #[error("live speed {0}: must be a positive, finite factor of real time")]
    Speed(f64),
    /// The server or one of its channels could not be created.
    #[error("live view on {addr}: {source}")]
    Server {
        /// Address asked for.
        addr: String,
        /// Cause.
        source: foxglove::FoxgloveError,
    },
}

/// Where to serve and how fast to run while watched.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    host: String,
    port: u16,
    speed: f64,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".to_owned(),
            port: 8765,
            speed: 1.0,
        }
    }
}

impl LiveOptions {
    /// `addr` is `HOST:PORT` (port 0: any free port); `speed` is simulated seconds per
    /// wall-clock second while a client is connected.
    pub fn new(addr: &str, speed: f64) -> Result<Self, LiveError> {
        let bad = || LiveError::Address(addr.to_owned());
        let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
        let port: u16 = port.parse().map_err(|_| bad())?;
        if host.is_empty() {
            return Err(bad());
        }
        if !(speed.is_finite() && speed > 0.0) {
            return Err(LiveError::Speed(speed));
        }
        Ok(Self {
            host: host.to_owned(),
            port,
            speed,
        })
    }

    /// The host to bind.
    pub fn host(&self) -> &str {
        &self.host
    }

    /// `HOST:PORT` as given.
    pub fn addr(&self) -> String {
        format!("{}:{}", self.host, self.port)
    }
}

/// One channel of the log, as the live view re-creates it.
pub(crate) struct ChannelSpec {
    pub mcap_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
}

/// A running WebSocket server carrying the log's channels.
pub struct LiveServer {
    server: Option<WebSocketServerHandle>,
    /// Keeps the channels' context alive as long as the server.
    _context: Arc<Context>,
    channels: BTreeMap<u16, Arc<RawChannel>>,
    speed: f64,
    /// Wall instant and simulated time at which pacing (re)started: pacing restarts
    /// whenever a client connects, so a late viewer does not see a burst of catch-up.
    anchor: Option<(Instant, u64)>,
}

impl LiveServer {
    /// Start the server with one channel per spec (its own context: nothing else in the
    /// process publishes to it).
    pub(crate) fn start(options: &LiveOptions, specs: &[ChannelSpec]) -> Result<Self, LiveError> {
        let err = |source| LiveError::Server {
            addr: options.addr(),
            source,
        };
        let context = Context::new();
        let mut channels = BTreeMap::new();
        for spec in specs {
            let channel = ChannelBuilder::new(&spec.topic)
                .message_encoding(&spec.message_encoding)
                .schema(Schema::new(
                    &spec.schema_name,
                    &spec.schema_encoding,
                    spec.schema_data.clone(),
                ))
                .context(&context)
                .build_raw()
                .map_err(err)?;
            channels.insert(spec.mcap_id, channel);
        }
        let server = WebSocketServer::new()
            .name("formation")
            .bind(&options.host, options.port)
            .capabilities([Capability::Time])
            .context(&context)
            .start_blocking()
            .map_err(err)?;
        Ok(Self {
            server: Some(server),
            _context: context,
            channels,
            speed: options.speed,
            anchor: None,
        })
    }

    /// The port the server listens on (the one asked for, or the free one picked for 0).
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, WebSocketServerHandle::port)
    }

    fn clients(&self) -> usize {
        self.server
            .as_ref()
            .map_or(0, WebSocketServerHandle::client_count)
    }

    /// Block until a client has subscribed to some channel (then give it a moment to
    /// subscribe to the rest), or `stop` is set. Returns whether a client came.
    pub fn wait_for_viewer(&self, stop: &AtomicBool) -> bool {
        while !stop.load(Ordering::Relaxed) {
            if self.channels.values().any(|c| c.has_sinks()) {
                // A viewer subscribes topic by topic as its panels ask for them.
                std::thread::sleep(Duration::from_millis(1500));
                return true;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        false
    }

    /// Announce simulated time `time_ns` (before the messages stamped with it).
    pub(crate) fn set_time(&self, time_ns: u64) {
        if let Some(server) = &self.server {
            server.broadcast_time(time_ns);
        }
    }

    /// Publish one message, stamped with simulated time, on the log channel `mcap_id`.
    pub(crate) fn publish(&self, mcap_id: u16, time_ns: u64, data: &[u8]) {
        if let Some(channel) = self.channels.get(&mcap_id) {
            channel.log_with_meta(
                data,
                PartialMetadata {
                    log_time: Some(time_ns),
                },
            );
        }
    }

    /// Sleep so that simulated time `time_ns` is not ahead of the wall clock (scaled by
    /// `speed`) while a client is connected.
    pub(crate) fn pace(&mut self, time_ns: u64) {
        if self.clients() == 0 {
            self.anchor = None;
            return;
        }
        let (wall0, sim0) = *self.anchor.get_or_insert((Instant::now(), time_ns));
        let due = wall0
            + Duration::from_secs_f64(time_ns.saturating_sub(sim0) as f64 * 1e-9 / self.speed);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }

    /// Stop the server (clients see the connection close).
    pub(crate) fn stop(&mut self) {
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.stop();
    }
}
