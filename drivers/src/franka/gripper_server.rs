//! The emulated Franka Hand's server: TCP 1338 (gripper protocol v3, 10-byte header) and the
//! 23-byte UDP GripperState stream. Actions run on a 1 ms kinematic model ([`HandSim`]) and
//! are answered only when they finish; TCP keeps being read while an action runs, so a Stop
//! can cut a Grasp or Move short (that action then answers Aborted).

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::fci::gripper::{
    self, CommandKind, ConnectStatus, GripperState, Header, Request, Response, Status,
};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream, UdpSocket};

use super::gripper_sim::{Action, ActionOutcome, HandConfig, HandSim};
use super::tcp::MessageReader;

/// Gripper server settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GripperServerConfig {
    /// TCP port (default 1338; 0 picks a free one).
    pub port: u16,
    /// GripperState rate, Hz (the real hand: about 10–15 Hz).
    pub state_rate_hz: f64,
    /// The hand model.
    pub hand: HandConfig,
}

impl Default for GripperServerConfig {
    fn default() -> Self {
        Self {
            port: gripper::TCP_PORT,
            state_rate_hz: 10.0,
            hand: HandConfig::default(),
        }
    }
}

/// Lets the owner reach into the running hand (place or remove an object, read the state).
#[derive(Debug, Clone)]
pub struct GripperControl {
    sim: Arc<Mutex<HandSim>>,
}

impl GripperControl {
    /// Places an object of `width` m between the fingers, or takes it away (`None`).
    pub fn set_object(&self, width: Option<f64>) {
        if let Ok(mut s) = self.sim.lock() {
            s.set_object(width);
        }
    }

    /// The hand's current state.
    pub fn state(&self) -> Option<super::gripper_sim::HandState> {
        self.sim.lock().ok().map(|s| s.state())
    }
}

/// A bound gripper server.
#[derive(Debug)]
pub struct GripperServer {
    listener: TcpListener,
    config: GripperServerConfig,
    sim: Arc<Mutex<HandSim>>,
    started: Instant,
}

impl GripperServer {
    /// Binds TCP on `ip:config.port`.
    pub async fn bind(ip: IpAddr, config: GripperServerConfig) -> std::io::Result<Self> {
        let listener = TcpListener::bind((ip, config.port)).await?;
        let sim = Arc::new(Mutex::new(HandSim::new(config.hand.clone())));
        Ok(Self {
            listener,
            config,
            sim,
            started: Instant::now(),
        })
    }

    /// The bound TCP address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// A handle to the hand model.
    pub fn control(&self) -> GripperControl {
        GripperControl {
            sim: self.sim.clone(),
        }
    }

    /// Serves clients one after another, forever.
    pub async fn serve(self) {
        loop {
            let (stream, peer) = match self.listener.accept().await {
                Ok(x) => x,
                Err(e) => {
                    tracing::warn!("gripper emulator: accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(10)).await;
                    continue;
                }
            };
            if let Err(e) = self.connection(stream, peer).await {
                tracing::info!("gripper emulator: connection {peer} ended: {e}");
            }
        }
    }

    async fn connection(&self, mut stream: TcpStream, peer: SocketAddr) -> anyhow_like::Result {
        let _ = stream.set_nodelay(true);
        let mut reader = MessageReader::<Header>::new(gripper::MAX_MESSAGE);
        let Some((_, bytes)) =
            tokio::time::timeout(Duration::from_secs(5), reader.next(&mut stream))
                .await
                .map_err(|_| anyhow_like::Error::msg("no Connect within 5 s"))??
        else {
            return Ok(());
        };
        let (h, req) = Request::decode(&bytes)?;
        let Request::Connect { version, udp_port } = req else {
            return Err(anyhow_like::Error::msg(
                "first gripper request is not Connect",
            ));
        };
        let status = if version == gripper::VERSION {
            ConnectStatus::Success
        } else {
            ConnectStatus::IncompatibleLibraryVersion
        };
        let reply = Response::Connect {
            status,
            version: gripper::VERSION,
        };
        stream.write_all(&reply.to_vec(h.command_id)?).await?;
        if status != ConnectStatus::Success {
            return Err(anyhow_like::Error::msg(
                "incompatible gripper library version",
            ));
        }
        let bind_ip = stream.local_addr()?.ip();
        let udp = UdpSocket::bind((bind_ip, 0)).await?;
        udp.connect((peer.ip(), udp_port)).await?;

        let mut kinds: HashMap<u32, CommandKind> = HashMap::new();
        let mut step = tokio::time::interval(Duration::from_millis(1));
        let period = Duration::from_secs_f64(1.0 / self.config.state_rate_hz.clamp(0.1, 1000.0));
        let mut publish = tokio::time::interval(period);
        let mut last_step = Instant::now();
        loop {
            let mut replies: Vec<(u32, ActionOutcome)> = Vec::new();
            tokio::select! {
                msg = reader.next(&mut stream) => {
                    let Some((_, bytes)) = msg? else { return Ok(()) };
                    let (h, req) = Request::decode(&bytes)?;
                    let id = h.command_id;
                    let mut sim = self.sim.lock().map_err(|_| anyhow_like::Error::msg("poisoned"))?;
                    let action = match req {
                        Request::Homing => Some((CommandKind::Homing, Action::Homing)),
                        Request::Move { width, speed } => {
                            Some((CommandKind::Move, Action::Move { width, speed }))
                        }
                        Request::Grasp(g) => Some((
                            CommandKind::Grasp,
                            Action::Grasp {
                                width: g.width,
                                epsilon_inner: g.epsilon_inner,
                                epsilon_outer: g.epsilon_outer,
                                speed: g.speed,
                                force: g.force,
                            },
                        )),
                        Request::Stop => {
                            kinds.insert(id, CommandKind::Stop);
                            if let Some(aborted) = sim.stop() {
                                replies.push(aborted);
                            }
                            replies.push((id, ActionOutcome::Success));
                            None
                        }
                        Request::Connect { .. } => {
                            return Err(anyhow_like::Error::msg("second Connect"));
                        }
                    };
                    if let Some((kind, action)) = action {
                        kinds.insert(id, kind);
                        replies.extend(sim.start(id, action));
                    }
                }
                _ = step.tick() => {
                    let now = Instant::now();
                    let dt = (now - last_step).as_secs_f64().min(0.05);
                    last_step = now;
                    let mut sim = self.sim.lock().map_err(|_| anyhow_like::Error::msg("poisoned"))?;
                    if let Some(done) = sim.step(dt) {
                        replies.push(done);
                    }
                }
                _ = publish.tick() => {
                    let st = self.sim.lock().map_err(|_| anyhow_like::Error::msg("poisoned"))?.state();
                    let g = GripperState {
                        message_id: self.started.elapsed().as_millis() as u32,
                        width: st.width,
                        max_width: st.max_width,
                        is_grasped: st.is_grasped,
                        temperature: st.temperature,
                    };
                    let mut buf = [0u8; gripper::STATE_SIZE];
                    if g.encode(&mut buf).is_ok() {
                        let _ = udp.send(&buf).await;
                    }
                }
            }
            for (id, outcome) in replies {
                let status = match outcome {
                    ActionOutcome::Success => Status::Success,
                    ActionOutcome::Fail => Status::Fail,
                    ActionOutcome::Unsuccessful => Status::Unsuccessful,
                    ActionOutcome::Aborted => Status::Aborted,
                };
                let r = match kinds.remove(&id) {
                    Some(CommandKind::Homing) => Response::Homing(status),
                    Some(CommandKind::Grasp) => Response::Grasp(status),
                    Some(CommandKind::Move) => Response::Move(status),
                    Some(CommandKind::Stop) => Response::Stop(status),
                    Some(CommandKind::Connect) | None => continue,
                };
                stream.write_all(&r.to_vec(id)?).await?;
            }
        }
    }
}

/// A tiny boxed-error result for the connection task (only logged).
mod anyhow_like {
    /// Boxed error.
    pub type Error = Box<dyn std::error::Error + Send + Sync>;
    /// Result of a connection.
    pub type Result = std::result::Result<(), Error>;

    /// Extension to build an [`Error`] from a message.
    pub trait Msg {
        /// Boxed error with `m` as text.
        fn msg(m: &str) -> Self;
    }

    impl Msg for Error {
        fn msg(m: &str) -> Self {
            m.to_owned().into()
        }
    }
}
use anyhow_like::Msg as _;
