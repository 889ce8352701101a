//! The bridge's Franka Hand client (gripper protocol v3) on tokio.
//!
//! Several commands may be outstanding at once on one connection (e.g. `stop()` from one task
//! while `grasp()` waits in another): responses are matched by command_id. Status mapping is
//! libfranka's: Success → `Ok(true)`, Unsuccessful → `Ok(false)`, Fail and Aborted → errors.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::fci::FciError;
use protocol::fci::gripper::{
    self, ConnectStatus, GraspRequest, GripperState, Header, Request, Response, Status,
};
use tokio::io::AsyncWriteExt;
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::{oneshot, watch};

use super::tcp::{MessageReader, ReadError};

/// Errors of the gripper client.
#[derive(Debug, thiserror::Error)]
pub enum GripperError {
    /// Socket error.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// Undecodable bytes from the hand.
    #[error("protocol: {0}")]
    Protocol(#[from] FciError),
    /// The server speaks another gripper version.
    #[error("incompatible library version (server version: {server}, library version: 3)")]
    IncompatibleVersion {
        /// The server's version.
        server: u16,
    },
    /// kFail: "Command failed!".
    #[error("gripper command failed")]
    CommandFailed,
    /// kAborted: "Command aborted!" (e.g. cut short by Stop).
    #[error("gripper command aborted")]
    Aborted,
    /// The server closed the connection with the command outstanding.
    #[error("gripper server closed the connection")]
    Closed,
    /// No state datagram in time.
    #[error("timeout waiting for a gripper state")]
    Timeout,
    /// The reply did not match the request.
    #[error("unexpected response {0:?}")]
    Unexpected(Box<Response>),
}

type Pending = Arc<Mutex<HashMap<u32, oneshot::Sender<Response>>>>;

/// A connected gripper. Cheap to clone; clones share the connection.
#[derive(Debug, Clone)]
pub struct Gripper {
    writer: Arc<tokio::sync::Mutex<OwnedWriteHalf>>,
    pending: Pending,
    next_id: Arc<AtomicU32>,
    states: watch::Receiver<Option<Result<GripperState, FciError>>>,
    server_version: u16,
    _tasks: Arc<TaskGuard>,
}

#[derive(Debug)]
struct TaskGuard(Vec<tokio::task::JoinHandle<()>>);

impl Drop for TaskGuard {
    fn drop(&mut self) {
        for t in &self.0 {
            t.abort();
        }
    }
}

fn resolve(addr: &str) -> Result<SocketAddr, GripperError> {
    if let Ok(ip) = addr.parse::<IpAddr>() {
        return Ok(SocketAddr::new(ip, gripper::TCP_PORT));
    }
    addr.parse::<SocketAddr>()
        .map_err(|e| GripperError::Io(std::io::Error::new(std::io::ErrorKind::InvalidInput, e)))
}

impl Gripper {
    /// Connects to the hand at `addr` (`"ip"` for port 1338, or `"ip:port"`).
    pub async fn connect(addr: &str) -> Result<Self, GripperError> {
        let addr = resolve(addr)?;
        let stream = TcpStream::connect(addr).await?;
        stream.set_nodelay(true)?;
        let local_ip = stream.local_addr()?.ip();
        let udp = UdpSocket::bind((local_ip, 0)).await?;
        let udp_port = udp.local_addr()?.port();
        let (mut rd, mut wr) = stream.into_split();
        wr.write_all(
            &Request::Connect {
                version: gripper::VERSION,
                udp_port,
            }
            .to_vec(0)?,
        )
        .await?;
        let mut reader = MessageReader::<Header>::new(gripper::MAX_MESSAGE);
        let connect = tokio::time::timeout(Duration::from_secs(5), reader.next(&mut rd))
            .await
            .map_err(|_| GripperError::Closed)?
            .map_err(read_error)?
            .ok_or(GripperError::Closed)?;
        let (_, response) = Response::decode(&connect.1)?;
        let server_version = match response {
            Response::Connect {
                status: ConnectStatus::Success,
                version,
            } => version,
            Response::Connect {
                status: ConnectStatus::IncompatibleLibraryVersion,
                version,
            } => return Err(GripperError::IncompatibleVersion { server: version }),
            other => return Err(GripperError::Unexpected(Box::new(other))),
        };
        let pending: Pending = Arc::new(Mutex::new(HashMap::new()));
        let reader_pending = pending.clone();
        let tcp_task = tokio::spawn(async move {
            while let Ok(Some((_, bytes))) = reader.next(&mut rd).await {
                match Response::decode(&bytes) {
                    Ok((h, r)) => {
                        let tx = reader_pending
                            .lock()
                            .ok()
                            .and_then(|mut p| p.remove(&h.command_id));
                        if let Some(tx) = tx {
                            let _ = tx.send(r);
                        }
                    }
                    Err(e) => {
                        tracing::warn!("gripper: bad response: {e}");
                        break;
                    }
                }
            }
            // Dropping the senders fails every outstanding command with Closed.
            if let Ok(mut p) = reader_pending.lock() {
                p.clear();
            }
        });
        let (state_tx, states) = watch::channel(None);
        let server_ip = addr.ip();
        let udp_task = tokio::spawn(async move {
            let mut buf = [0u8; 64];
            loop {
                let Ok((n, from)) = udp.recv_from(&mut buf).await else {
                    continue;
                };
                if from.ip() != server_ip {
                    continue;
                }
                let s = GripperState::decode(buf.get(..n).unwrap_or(&[]));
                if state_tx.send(Some(s)).is_err() {
                    break;
                }
            }
        });
        Ok(Self {
            writer: Arc::new(tokio::sync::Mutex::new(wr)),
            pending,
            next_id: Arc::new(AtomicU32::new(1)),
            states,
            server_version,
            _tasks: Arc::new(TaskGuard(vec![tcp_task, udp_task])),
        })
    }

    /// The version the server reported in its Connect reply.
    pub fn server_version(&self) -> u16 {
        self.server_version
    }

    async fn execute(&self, request: Request) -> Result<Status, GripperError> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let (tx, rx) = oneshot::channel();
        if let Ok(mut p) = self.pending.lock() {
            p.insert(id, tx);
        }
        let bytes = request.to_vec(id)?;
        self.writer.lock().await.write_all(&bytes).await?;
        let response = rx.await.map_err(|_| GripperError::Closed)?;
        let status = match (&request, &response) {
            (Request::Homing, Response::Homing(s))
            | (Request::Grasp(_), Response::Grasp(s))
            | (Request::Move { .. }, Response::Move(s))
            | (Request::Stop, Response::Stop(s)) => *s,
            // libfranka files responses by id only and ignores the command field.
            (
                _,
                Response::Homing(s) | Response::Grasp(s) | Response::Move(s) | Response::Stop(s),
            ) => *s,
            (_, other) => return Err(GripperError::Unexpected(Box::new(*other))),
        };
        Ok(status)
    }

    async fn action(&self, request: Request) -> Result<bool, GripperError> {
        match self.execute(request).await? {
            Status::Success => Ok(true),
            Status::Unsuccessful => Ok(false),
            Status::Fail => Err(GripperError::CommandFailed),
            Status::Aborted => Err(GripperError::Aborted),
        }
    }

    /// Homing: estimates the maximum width. Returns when finished.
    pub async fn homing(&self) -> Result<bool, GripperError> {
        self.action(Request::Homing).await
    }

    /// Moves the fingers to `width` m at `speed` m/s. Returns when finished.
    pub async fn move_to(&self, width: f64, speed: f64) -> Result<bool, GripperError> {
        self.action(Request::Move { width, speed }).await
    }

    /// Grasps: success iff `width − epsilon_inner < d < width + epsilon_outer` for the final
    /// opening d (libfranka's rule). Returns when finished.
    pub async fn grasp(
        &self,
        width: f64,
        speed: f64,
        force: f64,
        epsilon_inner: f64,
        epsilon_outer: f64,
    ) -> Result<bool, GripperError> {
        self.action(Request::Grasp(GraspRequest {
            width,
            epsilon_inner,
            epsilon_outer,
            speed,
            force,
        }))
        .await
    }

    /// Stops the running action (which then fails with [`GripperError::Aborted`]).
    pub async fn stop(&self) -> Result<bool, GripperError> {
        self.action(Request::Stop).await
    }

    /// The newest state received, if any.
    pub fn latest(&self) -> Option<GripperState> {
        self.states
            .borrow()
            .as_ref()
            .and_then(|r| r.as_ref().ok().copied())
    }

    /// libfranka `readOnce`: waits (up to 1 s) for the next state datagram.
    pub async fn read_once(&self) -> Result<GripperState, GripperError> {
        let mut rx = self.states.clone();
        rx.borrow_and_update();
        tokio::time::timeout(Duration::from_secs(1), rx.changed())
            .await
            .map_err(|_| GripperError::Timeout)?
            .map_err(|_| GripperError::Closed)?;
        let value = rx.borrow().clone();
        match value {
            Some(Ok(s)) => Ok(s),
            Some(Err(e)) => Err(e.into()),
            None => Err(GripperError::Timeout),
        }
    }
}

fn read_error(e: ReadError) -> GripperError {
    match e {
        ReadError::Io(e) => GripperError::Io(e),
        ReadError::Framing(e) => GripperError::Protocol(e),
    }
}
