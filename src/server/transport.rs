//! Message transports of the server: multipart frames addressed by a peer identity.
//!
//! [`ZmqTransport`] is a ZeroMQ ROUTER socket (the pure-Rust `zeromq` crate, pinned in the
//! workspace); [`MemoryTransport`] is an in-process stand-in for tests. The server only sees
//! the [`Transport`] trait.

use std::collections::HashMap;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::mpsc;
use zeromq::{RouterSocket, Socket, SocketEvent, SocketRecv, SocketSend, ZmqMessage};

/// Identity of a connected peer (the ROUTER identity frame), at most 255 bytes.
pub type PeerId = Vec<u8>;

/// What a transport delivers to the server.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    /// A multipart message from `peer` (identity frame already removed).
    Message {
        /// Sender.
        peer: PeerId,
        /// The frames after the identity.
        frames: Vec<Vec<u8>>,
    },
    /// `peer`'s connection is gone; its state can be freed.
    Disconnected {
        /// The peer that left.
        peer: PeerId,
    },
}

/// A transport failure (socket closed, bind failed, peer unknown).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("transport: {0}")]
pub struct TransportError(pub String);

/// Send and receive multipart frames with a peer identity.
pub trait Transport: Send {
    /// Waits for the next message or disconnection. Must be cancel-safe: the server drops
    /// the future when another event comes first, and no message may be lost by that.
    fn recv(&mut self) -> impl Future<Output = Result<Incoming, TransportError>> + Send;
    /// Sends `frames` to `peer`.
    fn send(
        &mut self,
        peer: &[u8],
        frames: Vec<Vec<u8>>,
    ) -> impl Future<Output = Result<(), TransportError>> + Send;
}

/// A ZeroMQ ROUTER socket bound to one endpoint.
pub struct ZmqTransport {
    socket: RouterSocket,
    disconnects: mpsc::UnboundedReceiver<PeerId>,
    endpoint: String,
}

impl ZmqTransport {
    /// Binds a ROUTER socket to `endpoint` (e.g. `tcp://127.0.0.1:5555`; port 0 picks a free
    /// port). Must run inside a tokio runtime.
    pub async fn bind(endpoint: &str) -> Result<Self, TransportError> {
        let mut socket = RouterSocket::new();
        let bound = socket
            .bind(endpoint)
            .await
            .map_err(|e| TransportError(format!("cannot bind {endpoint}: {e}")))?;
        let mut monitor = socket.monitor();
        let (tx, disconnects) = mpsc::unbounded_channel();
        // The monitor is a futures-channel receiver; the crate gives no way to await it
        // without the `futures` traits, so it is drained by polling. A disconnection is
        // noticed within this period.
        tokio::spawn(async move {
            loop {
                match monitor.try_recv() {
                    Ok(SocketEvent::Disconnected(peer)) => {
                        if tx.send(peer.to_vec()).is_err() {
                            break;
                        }
                    }
                    Ok(_) => {}
                    Err(e) if e.is_closed() => break,
                    Err(_) => tokio::time::sleep(Duration::from_millis(20)).await,
                }
            }
        });
        Ok(Self {
            socket,
            disconnects,
            endpoint: bound.to_string(),
        })
    }

    /// The endpoint actually bound (with the port resolved).
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }
}

impl Transport for ZmqTransport {
    async fn recv(&mut self) -> Result<Incoming, TransportError> {
        tokio::select! {
            biased;
            peer = self.disconnects.recv() => match peer {
                Some(peer) => Ok(Incoming::Disconnected { peer }),
                None => std::future::pending().await,
            },
            message = self.socket.recv() => {
                let message = message.map_err(|e| TransportError(e.to_string()))?;
                let mut frames = message.into_vec().into_iter().map(|b| b.to_vec());
                let peer = frames
                    .next()
                    .ok_or_else(|| TransportError("message without identity".into()))?;
                Ok(Incoming::Message { peer, frames: frames.collect() })
            }
        }
    }

    async fn send(&mut self, peer: &[u8], frames: Vec<Vec<u8>>) -> Result<(), TransportError> {
        let mut message = ZmqMessage::from(peer.to_vec());
        for frame in frames {
            message.push_back(frame.into());
        }
        self.socket
            .send(message)
            .await
            .map_err(|e| TransportError(e.to_string()))
    }
}

type Outboxes = Arc<Mutex<HashMap<PeerId, mpsc::UnboundedSender<Vec<Vec<u8>>>>>>;

/// In-process transport for tests: [`MemoryTransport::pair`] gives the server end and a
/// [`MemoryHub`] that makes clients.
pub struct MemoryTransport {
    inbox: mpsc::UnboundedReceiver<Incoming>,
    outboxes: Outboxes,
}

/// Makes [`MemoryClient`]s connected to a [`MemoryTransport`].
#[derive(Clone)]
pub struct MemoryHub {
    inbox: mpsc::UnboundedSender<Incoming>,
    outboxes: Outboxes,
}

/// One client of a [`MemoryTransport`]; dropping it reports a disconnection.
pub struct MemoryClient {
    peer: PeerId,
    inbox: mpsc::UnboundedSender<Incoming>,
    replies: mpsc::UnboundedReceiver<Vec<Vec<u8>>>,
    outboxes: Outboxes,
}

impl MemoryTransport {
    /// A connected server end and hub.
    pub fn pair() -> (Self, MemoryHub) {
        let (tx, inbox) = mpsc::unbounded_channel();
        let outboxes: Outboxes = Arc::default();
        (
            Self {
                inbox,
                outboxes: outboxes.clone(),
            },
            MemoryHub {
                inbox: tx,
                outboxes,
            },
        )
    }
}

impl MemoryHub {
    /// A new client with identity `peer`.
    pub fn connect(&self, peer: &[u8]) -> MemoryClient {
        let (tx, replies) = mpsc::unbounded_channel();
        if let Ok(mut map) = self.outboxes.lock() {
            map.insert(peer.to_vec(), tx);
        }
        MemoryClient {
            peer: peer.to_vec(),
            inbox: self.inbox.clone(),
            replies,
            outboxes: self.outboxes.clone(),
        }
    }
}

impl MemoryClient {
    /// Sends a multipart message to the server.
    pub fn send(&self, frames: Vec<Vec<u8>>) {
        let _ = self.inbox.send(Incoming::Message {
            peer: self.peer.clone(),
            frames,
        });
    }

    /// Waits for the next reply (None once the server is gone).
    pub async fn recv(&mut self) -> Option<Vec<Vec<u8>>> {
        self.replies.recv().await
    }
}

impl Drop for MemoryClient {
    fn drop(&mut self) {
        if let Ok(mut map) = self.outboxes.lock() {
            map.remove(&self.peer);
        }
        let _ = self.inbox.send(Incoming::Disconnected {
            peer: self.peer.clone(),
        });
    }
}

impl Transport for MemoryTransport {
    async fn recv(&mut self) -> Result<Incoming, TransportError> {
        self.inbox
            .recv()
            .await
            .ok_or_else(|| TransportError("memory transport closed".into()))
    }

    async fn send(&mut self, peer: &[u8], frames: Vec<Vec<u8>>) -> Result<(), TransportError> {
        let map = self
            .outboxes
            .lock()
            .map_err(|_| TransportError("poisoned".into()))?;
        match map.get(peer) {
            Some(tx) => tx
                .send(frames)
                .map_err(|_| TransportError("peer gone".into())),
            None => Err(TransportError("peer not found".into())),
        }
    }
}
