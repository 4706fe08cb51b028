//! A minimal async Rust client of the protocol (ZeroMQ DEALER), used by the tests and the
//! benchmarks; the Python client is `ridegym.remote`.

use std::time::Duration;

use zeromq::{DealerSocket, Socket, SocketRecv, SocketSend, ZmqMessage};

use super::protocol::{self, Reply, Request};

/// A DEALER connection to a server.
pub struct RemoteClient {
    socket: DealerSocket,
    next_id: u64,
    timeout: Duration,
}

impl RemoteClient {
    /// Connects to `endpoint` (e.g. `tcp://127.0.0.1:5555`); replies are awaited at most
    /// `timeout`.
    pub async fn connect(endpoint: &str, timeout: Duration) -> Result<Self, String> {
        let mut socket = DealerSocket::new();
        tokio::time::timeout(timeout, socket.connect(endpoint))
            .await
            .map_err(|_| format!("connect to {endpoint} timed out"))?
            .map_err(|e| format!("connect to {endpoint}: {e}"))?;
        Ok(Self {
            socket,
            next_id: 1,
            timeout,
        })
    }

    /// Sends raw frames.
    pub async fn send_frames(&mut self, frames: Vec<Vec<u8>>) -> Result<(), String> {
        let mut iter = frames.into_iter();
        let first = iter.next().ok_or("no frames")?;
        let mut message = ZmqMessage::from(first);
        for f in iter {
            message.push_back(f.into());
        }
        self.socket.send(message).await.map_err(|e| e.to_string())
    }

    /// Receives one reply's frames, or an error on timeout.
    pub async fn recv_frames(&mut self) -> Result<Vec<Vec<u8>>, String> {
        let message = tokio::time::timeout(self.timeout, self.socket.recv())
            .await
            .map_err(|_| "timed out waiting for a reply".to_owned())?
            .map_err(|e| e.to_string())?;
        Ok(message.into_vec().into_iter().map(|b| b.to_vec()).collect())
    }

    /// Sends one raw message and decodes the reply.
    pub async fn raw(&mut self, bytes: Vec<u8>) -> Result<(u64, Reply), String> {
        self.send_frames(vec![bytes]).await?;
        let frames = self.recv_frames().await?;
        let [payload] = <[Vec<u8>; 1]>::try_from(frames)
            .map_err(|f| format!("expected 1 reply frame, got {}", f.len()))?;
        protocol::decode_reply(&payload)
    }

    /// Sends `request` with a fresh request id and returns the reply, checking the echoed id.
    pub async fn request(&mut self, request: &Request) -> Result<Reply, String> {
        let id = self.next_id;
        self.next_id += 1;
        let (rid, reply) = self.raw(protocol::encode_request(id, request)).await?;
        if rid != id {
            return Err(format!("reply to request {rid}, expected {id}"));
        }
        Ok(reply)
    }
}
