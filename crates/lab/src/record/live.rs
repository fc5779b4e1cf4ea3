//! The Foxglove WebSocket server of a [`Recorder`](super::Recorder) (cargo feature `live`).

use std::sync::{Arc, Condvar, Mutex};

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, FoxgloveError, WebSocketServer, WebSocketServerHandle};

use super::LiveOptions;

/// Whether a client has subscribed to any channel.
#[derive(Default)]
struct Subscribed {
    any: Mutex<bool>,
    changed: Condvar,
}

impl ServerListener for Subscribed {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        *self.any.lock().unwrap_or_else(|e| e.into_inner()) = true;
        self.changed.notify_all();
    }
}

/// A Foxglove WebSocket server on a recorder's context.
pub(super) struct LiveServer {
    handle: Option<WebSocketServerHandle>,
    subscribed: Arc<Subscribed>,
    pub(super) url: String,
}

impl LiveServer {
    pub(super) fn start(ctx: &Arc<Context>, opts: &LiveOptions) -> Result<Self, FoxgloveError> {
        let subscribed = Arc::new(Subscribed::default());
        let handle = WebSocketServer::new()
            .name("terrastride")
            .bind(opts.host.clone(), opts.port)
            .context(ctx)
            .listener(subscribed.clone())
            .start_blocking()?;
        let host = if opts.host.contains(':') {
            format!("[{}]", opts.host)
        } else {
            opts.host.clone()
        };
        let url = format!("ws://{host}:{}", handle.port());
        Ok(LiveServer {
            handle: Some(handle),
            subscribed,
            url,
        })
    }

    pub(super) fn wait_for_subscriber(&self) {
        let mut any = self
            .subscribed
            .any
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        while !*any {
            any = self
                .subscribed
                .changed
                .wait(any)
                .unwrap_or_else(|e| e.into_inner());
        }
    }

    pub(super) fn stop(&mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
    }
}
