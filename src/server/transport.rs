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

impl ZmqTransport {
    /// Binds `endpoint` behind a frame-size guard: a TCP relay on the public address that
    /// follows the ZMTP framing of what peers send and closes a connection whose frame or
    /// multipart message announces more than `max_message_bytes` (+64 KiB for the envelope
    /// of commands), before zeromq would reserve memory for it. zeromq 0.7 has no
    /// ZMQ_MAXMSGSIZE and reserves an announced frame's length up front, so without this a
    /// 10-byte header announcing 1 TiB aborts the process. The ROUTER socket itself listens
    /// on an ephemeral loopback port. `ipc://` endpoints are bound directly (local peers).
    pub async fn bind_guarded(
        endpoint: &str,
        max_message_bytes: usize,
    ) -> Result<Self, TransportError> {
        let Some(addr) = endpoint.strip_prefix("tcp://") else {
            return Self::bind(endpoint).await;
        };
        let listener = tokio::net::TcpListener::bind(addr.replace(['[', ']'], ""))
            .await
            .map_err(|e| TransportError(format!("cannot bind {endpoint}: {e}")))?;
        let public = listener
            .local_addr()
            .map_err(|e| TransportError(e.to_string()))?;
        let mut inner = Self::bind("tcp://127.0.0.1:0").await?;
        let internal = inner
            .endpoint
            .strip_prefix("tcp://")
            .unwrap_or(&inner.endpoint)
            .to_owned();
        let limit = max_message_bytes.saturating_add(64 << 10) as u64;
        tokio::spawn(async move {
            loop {
                let Ok((client, _)) = listener.accept().await else {
                    // Out of file descriptors or similar: back off instead of spinning.
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                };
                let internal = internal.clone();
                tokio::spawn(async move {
                    if let Ok(upstream) = tokio::net::TcpStream::connect(&internal).await {
                        relay(client, upstream, limit).await;
                    }
                });
            }
        });
        inner.endpoint = match public {
            std::net::SocketAddr::V4(a) => format!("tcp://{a}"),
            std::net::SocketAddr::V6(a) => format!("tcp://[{}]:{}", a.ip(), a.port()),
        };
        Ok(inner)
    }
}

/// Follows the ZMTP 3 framing of a byte stream: a 64-byte greeting, then frames of a flags
/// byte (0x01 more, 0x02 long, 0x04 command), a 1- or 8-byte big-endian size and the body.
///
/// The greeting must announce the NULL mechanism: zeromq 0.7 implements no other, yet it
/// answers any mechanism with READY, so a PLAIN or CURVE peer would believe itself
/// authenticated (or encrypted). Such a peer is closed before its greeting is complete, so
/// the server never sends it READY. Authentication is the hello's token instead.
///
/// [RFC 23](https://rfc.zeromq.org/spec/23/): signature `ff` + 8 bytes + `7f` (bytes 0-9),
/// version (10-11), mechanism (12-31, ASCII, NUL-padded), as-server (32), filler.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameGuard {
    limit: u64,
    greeting_left: u64,
    header: Vec<u8>,
    body_left: u64,
    message_bytes: u64,
}

impl FrameGuard {
    /// A guard refusing frames and multipart messages over `limit` bytes.
    pub fn new(limit: u64) -> Self {
        Self {
            limit,
            greeting_left: 64,
            header: Vec::with_capacity(9),
            body_left: 0,
            message_bytes: 0,
        }
    }

    /// Feeds the next bytes of the stream; `Err` names the violation (close the connection).
    pub fn feed(&mut self, mut bytes: &[u8]) -> Result<(), String> {
        while !bytes.is_empty() {
            if self.greeting_left > 0 {
                let at = (64 - self.greeting_left) as usize;
                let take = (self.greeting_left as usize).min(bytes.len());
                for (i, &b) in bytes[..take].iter().enumerate() {
                    let pos = at + i;
                    if pos == 0 && b != 0xff {
                        return Err("not a ZMTP greeting".into());
                    }
                    if (12..32).contains(&pos) && b != NULL_MECHANISM[pos - 12] {
                        return Err(
                            "the greeting announces a security mechanism other than NULL \
                             (the server authenticates by the hello's token)"
                                .into(),
                        );
                    }
                }
                self.greeting_left -= take as u64;
                bytes = &bytes[take..];
            } else if self.body_left > 0 {
                let take = (self.body_left.min(bytes.len() as u64)) as usize;
                self.body_left -= take as u64;
                bytes = &bytes[take..];
            } else {
                self.header.push(bytes[0]);
                bytes = &bytes[1..];
                let flags = self.header[0];
                let need = if flags & 0x02 != 0 { 9 } else { 2 };
                if self.header.len() < need {
                    continue;
                }
                let size = if need == 9 {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&self.header[1..9]);
                    u64::from_be_bytes(b)
                } else {
                    u64::from(self.header[1])
                };
                self.header.clear();
                if flags & 0x04 == 0 {
                    self.message_bytes = self.message_bytes.saturating_add(size);
                    if self.message_bytes > self.limit {
                        return Err(format!(
                            "message of at least {} bytes exceeds {}",
                            self.message_bytes, self.limit
                        ));
                    }
                    if flags & 0x01 == 0 {
                        self.message_bytes = 0;
                    }
                } else if size > self.limit {
                    return Err(format!("command of {size} bytes exceeds {}", self.limit));
                }
                self.body_left = size;
            }
        }
        Ok(())
    }
}

/// The greeting's mechanism field for NULL: the name, NUL-padded to 20 bytes.
const NULL_MECHANISM: [u8; 20] = *b"NULL\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0";

async fn relay(client: tokio::net::TcpStream, upstream: tokio::net::TcpStream, limit: u64) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let _ = client.set_nodelay(true);
    let _ = upstream.set_nodelay(true);
    let (mut client_read, mut client_write) = client.into_split();
    let (mut up_read, mut up_write) = upstream.into_split();
    let inbound = async {
        let mut guard = FrameGuard::new(limit);
        let mut buf = vec![0u8; 64 << 10];
        loop {
            let n = match client_read.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            if guard.feed(&buf[..n]).is_err() || up_write.write_all(&buf[..n]).await.is_err() {
                break;
            }
        }
    };
    let outbound = async {
        let mut buf = vec![0u8; 64 << 10];
        loop {
            let n = match up_read.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            if client_write.write_all(&buf[..n]).await.is_err() {
                break;
            }
        }
    };
    // Either side ending closes both: the ROUTER then sees the peer disconnect.
    tokio::select! {
        _ = inbound => {},
        _ = outbound => {},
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

#[cfg(test)]
mod tests {
    use super::FrameGuard;

    fn greeting_with(mechanism: &[u8]) -> Vec<u8> {
        let mut g = vec![0xff, 0, 0, 0, 0, 0, 0, 0, 0, 0x7f, 3, 0];
        g.extend_from_slice(mechanism);
        g.resize(64, 0);
        g
    }

    fn greeting() -> Vec<u8> {
        greeting_with(b"NULL")
    }

    #[test]
    fn guard_closes_a_peer_announcing_plain_or_curve_before_its_greeting_is_complete() {
        for mechanism in [&b"PLAIN"[..], b"CURVE", b"NULLX", b"NUL"] {
            let g = greeting_with(mechanism);
            // Byte by byte: the refusal comes at the first wrong mechanism byte, so the
            // rest of the greeting (which the server needs before READY) is never relayed.
            let mut guard = FrameGuard::new(1000);
            let failed_at = g.iter().position(|b| guard.feed(&[*b]).is_err());
            let at = failed_at.expect("refused");
            assert!((12..32).contains(&at), "{mechanism:?} refused at byte {at}");
        }
    }

    #[test]
    fn guard_passes_small_frames_split_anywhere() {
        let mut stream = greeting();
        stream.extend_from_slice(&[0x04, 3, b'a', b'b', b'c']); // command
        stream.extend_from_slice(&[0x01, 2, 1, 2]); // more
        stream.extend_from_slice(&[0x02, 0, 0, 0, 0, 0, 0, 1, 0]); // long, 256 bytes
        stream.extend_from_slice(&[7u8; 256]);
        for split in [1, 3, 9, 64, 65, 70, 500] {
            let mut g = FrameGuard::new(1000);
            for chunk in stream.chunks(split) {
                g.feed(chunk).expect("within limit");
            }
        }
    }

    #[test]
    fn guard_refuses_announced_huge_frame_and_large_multipart_sum() {
        let mut g = FrameGuard::new(1000);
        g.feed(&greeting()).expect("greeting");
        let mut huge = vec![0x02];
        huge.extend_from_slice(&(1u64 << 40).to_be_bytes());
        assert!(g.feed(&huge).is_err());
        let mut g = FrameGuard::new(1000);
        g.feed(&greeting()).expect("greeting");
        for _ in 0..3 {
            g.feed(&[0x01, 255]).expect("frame header");
            g.feed(&[0u8; 255]).expect("body");
        }
        assert!(g.feed(&[0x01, 255]).is_err(), "4 x 255 > 1000");
        assert!(FrameGuard::new(10).feed(&[0x00]).is_err(), "not a greeting");
    }
}
