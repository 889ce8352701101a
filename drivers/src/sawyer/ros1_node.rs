//! A minimal ROS 1 node on tokio over the sans-IO codecs of `protocol::ros1`: master API
//! (register/unregister publisher and subscriber, `getParam`/`setParam`, `getPid`), a slave
//! XML-RPC server (`requestTopic`, `publisherUpdate`, `getPid`, ...), TCPROS publishers
//! (latched or not, `tcp_nodelay`, error header on a wrong md5sum) and subscribers
//! (reconnecting while the publisher is listed).
//!
//! Failure handling: every peer read has a time limit (a header within 2 s; a message that
//! stops mid-frame for 1 s ends the connection); every decode error is typed, logged, counted
//! and ends only that connection; the master is polled every second and a restart (new pid)
//! or a return after a loss re-registers everything. What happened is reported as
//! [`NodeEvent`]s.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::ros1::http::{self, HttpDecoder};
use protocol::ros1::msg::RosMessage;
use protocol::ros1::tcpros::{
    ConnectionHeader, FrameDecoder, MAX_HEADER_LEN, encode_frame, error_header,
};
use protocol::ros1::xmlrpc::{self, Value};
use protocol::ros1::{MAX_FRAME_LEN, Ros1Error};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use crate::netft::sim::mono_ns;
use crate::tap::{TapDirection, TapTransport, WireTap, tap_frame};

/// Time limit of one XML-RPC call.
pub const XMLRPC_TIMEOUT: Duration = Duration::from_secs(2);
/// Time limit for a peer's connection header.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(2);
/// A message that stops arriving mid-frame for this long ends the connection.
pub const MID_MESSAGE_TIMEOUT: Duration = Duration::from_secs(1);
/// A subscriber that does not take a frame within this long is dropped.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Frames queued per subscriber connection; more are dropped (and counted).
pub const QUEUE_FRAMES: usize = 16;
/// How often the master is polled.
pub const MASTER_POLL: Duration = Duration::from_secs(1);

/// Errors of the node.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Socket error.
    #[error("ROS 1 I/O with {peer}: {source}")]
    Io {
        /// Who.
        peer: String,
        /// What.
        source: std::io::Error,
    },
    /// A malformed or refused exchange.
    #[error("ROS 1 with {peer}: {source}")]
    Protocol {
        /// Who.
        peer: String,
        /// What.
        source: Ros1Error,
    },
    /// No answer in time.
    #[error("ROS 1: {0} timed out")]
    Timeout(String),
    /// A URI that is not `http://host:port[/]`.
    #[error("ROS 1: bad URI {0:?}")]
    BadUri(String),
}

impl NodeError {
    fn io(peer: &str, source: std::io::Error) -> Self {
        Self::Io {
            peer: peer.to_owned(),
            source,
        }
    }
    fn proto(peer: &str, source: Ros1Error) -> Self {
        Self::Protocol {
            peer: peer.to_owned(),
            source,
        }
    }
}

/// Something that happened on the node's connections.
#[derive(Debug, Clone, PartialEq)]
pub enum NodeEvent {
    /// The master did not answer.
    MasterLost(String),
    /// The master answers again (everything was registered anew).
    MasterBack,
    /// The master restarted (new pid; everything was registered anew).
    MasterRestarted,
    /// A subscription is connected to a publisher.
    PublisherConnected {
        /// Topic.
        topic: String,
        /// Publisher's XML-RPC URI.
        publisher: String,
    },
    /// A subscription's connection ended.
    PublisherLost {
        /// Topic.
        topic: String,
        /// Publisher's XML-RPC URI.
        publisher: String,
        /// Why.
        reason: String,
    },
    /// A subscriber connected to one of our publications.
    SubscriberConnected {
        /// Topic.
        topic: String,
        /// The subscriber's caller id.
        callerid: String,
    },
    /// A peer was refused (bad header, wrong md5sum, unknown topic).
    Refused {
        /// Topic (if known).
        topic: String,
        /// Why.
        reason: String,
    },
}

/// Counters of the node.
#[derive(Debug, Default)]
pub struct NodeCounters {
    /// Frames sent to subscribers.
    pub frames_out: AtomicU64,
    /// Frames dropped because a subscriber's queue was full.
    pub frames_dropped: AtomicU64,
    /// Frames received on subscriptions.
    pub frames_in: AtomicU64,
    /// Frames received but dropped because the reader was behind.
    pub frames_skipped: AtomicU64,
    /// Connections ended by a protocol error or a time limit.
    pub bad_peers: AtomicU64,
    /// XML-RPC calls served.
    pub xmlrpc_served: AtomicU64,
}

/// Configuration of a node.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// Node name (`/hrc_bridge`).
    pub name: String,
    /// `ROS_MASTER_URI`, `http://host:port/`.
    pub master_uri: String,
    /// Host name or address peers use to reach this node (`ROS_IP` / `ROS_HOSTNAME`).
    pub advertise_host: String,
    /// Local address the XML-RPC and TCPROS servers bind (port 0 = any).
    pub bind: IpAddr,
    /// Copy of every TCPROS frame (headers too) and XML-RPC body, if set.
    pub tap: Option<WireTap>,
}

/// `http://host:port/path` → (`host:port`, path).
pub fn parse_uri(uri: &str) -> Result<(String, String), NodeError> {
    let rest = uri
        .strip_prefix("http://")
        .ok_or_else(|| NodeError::BadUri(uri.to_owned()))?;
    let (authority, path) = match rest.find('/') {
        Some(i) => (&rest[..i], &rest[i..]),
        None => (rest, "/"),
    };
    let ok = authority
        .rsplit_once(':')
        .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok());
    if !ok {
        return Err(NodeError::BadUri(uri.to_owned()));
    }
    Ok((authority.to_owned(), path.to_owned()))
}

/// One XML-RPC call to `uri`.
pub async fn xmlrpc_call(
    uri: &str,
    method: &str,
    params: &[Value],
    tap: Option<&WireTap>,
) -> Result<xmlrpc::Response, NodeError> {
    let (authority, path) = parse_uri(uri)?;
    let work = async {
        let mut s = TcpStream::connect(authority.as_str())
            .await
            .map_err(|e| NodeError::io(uri, e))?;
        let _ = s.set_nodelay(true);
        let peer = s.peer_addr().ok();
        let body = xmlrpc::encode_call(method, params);
        let req = http::encode_request(&authority, &path, &body);
        s.write_all(&req).await.map_err(|e| NodeError::io(uri, e))?;
        tap_frame(
            tap,
            TapDirection::Tx,
            TapTransport::Tcp,
            peer,
            body.as_bytes(),
        );
        let msg = read_http(&mut s, uri).await?;
        tap_frame(tap, TapDirection::Rx, TapTransport::Tcp, peer, &msg.body);
        let status = msg.status().map_err(|e| NodeError::proto(uri, e))?;
        if status != 200 {
            return Err(NodeError::proto(
                uri,
                Ros1Error::Http(format!("status {status}")),
            ));
        }
        let text = msg.body_text().map_err(|e| NodeError::proto(uri, e))?;
        xmlrpc::decode_response(text).map_err(|e| NodeError::proto(uri, e))
    };
    tokio::time::timeout(XMLRPC_TIMEOUT, work)
        .await
        .map_err(|_| NodeError::Timeout(format!("{method} to {uri}")))?
}

/// An XML-RPC call of the ROS APIs: the `value` of a `[1, status, value]` reply.
pub async fn ros_call(
    uri: &str,
    method: &str,
    params: &[Value],
    tap: Option<&WireTap>,
) -> Result<Value, NodeError> {
    let r = xmlrpc_call(uri, method, params, tap).await?;
    xmlrpc::ros_value(r).map_err(|e| NodeError::proto(&format!("{uri} {method}"), e))
}

async fn read_http(s: &mut TcpStream, peer: &str) -> Result<http::HttpMessage, NodeError> {
    let mut d = HttpDecoder::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = s.read(&mut buf).await.map_err(|e| NodeError::io(peer, e))?;
        d.extend(buf.get(..n).unwrap_or_default());
        if let Some(m) = d.decode(n == 0).map_err(|e| NodeError::proto(peer, e))? {
            return Ok(m);
        }
    }
}

struct PubTopic {
    topic: String,
    ty: &'static str,
    md5: &'static str,
    definition: &'static str,
    latched: bool,
    latest: Mutex<Option<Arc<Vec<u8>>>>,
    conns: Mutex<Vec<mpsc::Sender<Arc<Vec<u8>>>>>,
}

struct SubTopic {
    topic: String,
    ty: &'static str,
    md5: &'static str,
    definition: &'static str,
    tx: mpsc::Sender<Incoming>,
    conns: Mutex<HashMap<String, JoinHandle<()>>>,
}

/// What a subscription delivers.
#[derive(Debug, Clone)]
pub struct Incoming {
    /// The serialised message (no length prefix).
    pub body: Vec<u8>,
    /// Receive time ([`crate::netft::mono_ns`]).
    pub mono_ns: u64,
}

struct Shared {
    name: String,
    master_uri: String,
    advertise_host: String,
    api_uri: Mutex<String>,
    tcpros_port: Mutex<u16>,
    pubs: Mutex<HashMap<String, Arc<PubTopic>>>,
    subs: Mutex<HashMap<String, Arc<SubTopic>>>,
    events: mpsc::UnboundedSender<NodeEvent>,
    counters: NodeCounters,
    tap: Option<WireTap>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Shared {
    fn api_uri(&self) -> String {
        lock(&self.api_uri).clone()
    }
    fn event(&self, e: NodeEvent) {
        let _ = self.events.send(e);
    }
    async fn master(&self, method: &str, mut params: Vec<Value>) -> Result<Value, NodeError> {
        params.insert(0, Value::from(self.name.as_str()));
        ros_call(&self.master_uri, method, &params, self.tap.as_ref()).await
    }
}

/// A running ROS 1 node. Dropping it ends its tasks (without unregistering: call
/// [`Ros1Node::shutdown`] for that).
pub struct Ros1Node {
    shared: Arc<Shared>,
    events: Mutex<Option<mpsc::UnboundedReceiver<NodeEvent>>>,
    tasks: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Ros1Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros1Node")
            .field("name", &self.shared.name)
            .field("api", &self.shared.api_uri())
            .finish_non_exhaustive()
    }
}

impl Ros1Node {
    /// Binds the XML-RPC and TCPROS servers and checks that the master answers.
    pub async fn start(config: NodeConfig) -> Result<Self, NodeError> {
        parse_uri(&config.master_uri)?;
        let xml = TcpListener::bind(SocketAddr::new(config.bind, 0))
            .await
            .map_err(|e| NodeError::io("bind XML-RPC", e))?;
        let tcpros = TcpListener::bind(SocketAddr::new(config.bind, 0))
            .await
            .map_err(|e| NodeError::io("bind TCPROS", e))?;
        let xml_port = xml
            .local_addr()
            .map_err(|e| NodeError::io("XML-RPC", e))?
            .port();
        let tcpros_port = tcpros
            .local_addr()
            .map_err(|e| NodeError::io("TCPROS", e))?
            .port();
        let (events_tx, events_rx) = mpsc::unbounded_channel();
        let name = if config.name.starts_with('/') {
            config.name.clone()
        } else {
            format!("/{}", config.name)
        };
        let shared = Arc::new(Shared {
            name,
            master_uri: config.master_uri.clone(),
            api_uri: Mutex::new(format!("http://{}:{xml_port}/", config.advertise_host)),
            advertise_host: config.advertise_host.clone(),
            tcpros_port: Mutex::new(tcpros_port),
            pubs: Mutex::new(HashMap::new()),
            subs: Mutex::new(HashMap::new()),
            events: events_tx,
            counters: NodeCounters::default(),
            tap: config.tap.clone(),
        });
        let pid = master_pid(&shared).await?;
        let tasks = vec![
            tokio::spawn(serve_xmlrpc(xml, Arc::clone(&shared))),
            tokio::spawn(serve_tcpros(tcpros, Arc::clone(&shared))),
            tokio::spawn(watch_master(Arc::clone(&shared), pid)),
        ];
        Ok(Self {
            shared,
            events: Mutex::new(Some(events_rx)),
            tasks,
        })
    }

    /// The node's name.
    pub fn name(&self) -> &str {
        &self.shared.name
    }

    /// The node's slave API URI.
    pub fn api_uri(&self) -> String {
        self.shared.api_uri()
    }

    /// The master's URI.
    pub fn master_uri(&self) -> &str {
        &self.shared.master_uri
    }

    /// The node's event stream (once).
    pub fn take_events(&self) -> Option<mpsc::UnboundedReceiver<NodeEvent>> {
        lock(&self.events).take()
    }

    /// Counters.
    pub fn counters(&self) -> &NodeCounters {
        &self.shared.counters
    }

    /// Advertises `topic` with type `M`; `latched` resends the last message to new subscribers.
    pub async fn advertise<M: RosMessage>(
        &self,
        topic: &str,
        latched: bool,
    ) -> Result<Publisher<M>, NodeError> {
        let t = Arc::new(PubTopic {
            topic: topic.to_owned(),
            ty: M::TYPE,
            md5: M::MD5SUM,
            definition: M::DEFINITION,
            latched,
            latest: Mutex::new(None),
            conns: Mutex::new(Vec::new()),
        });
        lock(&self.shared.pubs).insert(topic.to_owned(), Arc::clone(&t));
        register_publisher(&self.shared, &t).await?;
        Ok(Publisher {
            topic: t,
            shared: Arc::clone(&self.shared),
            _m: std::marker::PhantomData,
        })
    }

    /// Subscribes `topic` with type `M`; at most `queue` messages wait for the reader (more
    /// are dropped and counted in [`NodeCounters::frames_skipped`]).
    pub async fn subscribe<M: RosMessage>(
        &self,
        topic: &str,
        queue: usize,
    ) -> Result<mpsc::Receiver<Incoming>, NodeError> {
        let (tx, rx) = mpsc::channel(queue.max(1));
        let t = Arc::new(SubTopic {
            topic: topic.to_owned(),
            ty: M::TYPE,
            md5: M::MD5SUM,
            definition: M::DEFINITION,
            tx,
            conns: Mutex::new(HashMap::new()),
        });
        lock(&self.shared.subs).insert(topic.to_owned(), Arc::clone(&t));
        register_subscriber(&self.shared, &t).await?;
        Ok(rx)
    }

    /// `getParam`.
    pub async fn get_param(&self, key: &str) -> Result<Value, NodeError> {
        self.shared.master("getParam", vec![key.into()]).await
    }

    /// `setParam`.
    pub async fn set_param(&self, key: &str, value: Value) -> Result<(), NodeError> {
        self.shared
            .master("setParam", vec![key.into(), value])
            .await
            .map(drop)
    }

    /// Unregisters every publication and subscription (best effort) and ends the tasks.
    pub async fn shutdown(&mut self) {
        let api = self.shared.api_uri();
        let pubs: Vec<String> = lock(&self.shared.pubs).keys().cloned().collect();
        let subs: Vec<String> = lock(&self.shared.subs).keys().cloned().collect();
        for t in pubs {
            let _ = self
                .shared
                .master("unregisterPublisher", vec![t.into(), api.as_str().into()])
                .await;
        }
        for t in subs {
            let _ = self
                .shared
                .master("unregisterSubscriber", vec![t.into(), api.as_str().into()])
                .await;
        }
        self.abort();
    }

    fn abort(&mut self) {
        for t in self.tasks.drain(..) {
            t.abort();
        }
        for s in lock(&self.shared.subs).values() {
            for (_, h) in lock(&s.conns).drain() {
                h.abort();
            }
        }
        for p in lock(&self.shared.pubs).values() {
            lock(&p.conns).clear();
        }
    }
}

impl Drop for Ros1Node {
    fn drop(&mut self) {
        self.abort();
    }
}

/// A publication. `publish` serialises, queues to every connected subscriber and returns.
pub struct Publisher<M> {
    topic: Arc<PubTopic>,
    shared: Arc<Shared>,
    _m: std::marker::PhantomData<fn(M)>,
}

impl<M> std::fmt::Debug for Publisher<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("topic", &self.topic.topic)
            .finish_non_exhaustive()
    }
}

impl<M: RosMessage> Publisher<M> {
    /// Sends `msg` to every connected subscriber; returns how many it was queued for.
    pub fn publish(&self, msg: &M) -> usize {
        let mut frame = Vec::with_capacity(64);
        encode_frame(msg, &mut frame);
        let frame = Arc::new(frame);
        if self.topic.latched {
            *lock(&self.topic.latest) = Some(Arc::clone(&frame));
        }
        let mut conns = lock(&self.topic.conns);
        conns.retain(|c| !c.is_closed());
        let mut n = 0;
        for c in conns.iter() {
            match c.try_send(Arc::clone(&frame)) {
                Ok(()) => n += 1,
                Err(_) => {
                    self.shared
                        .counters
                        .frames_dropped
                        .fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        n
    }

    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        let mut conns = lock(&self.topic.conns);
        conns.retain(|c| !c.is_closed());
        conns.len()
    }

    /// The topic.
    pub fn topic(&self) -> &str {
        &self.topic.topic
    }
}

async fn master_pid(shared: &Shared) -> Result<i32, NodeError> {
    let v = shared.master("getPid", vec![]).await?;
    v.as_int().ok_or_else(|| {
        NodeError::proto(
            &shared.master_uri,
            Ros1Error::Xml(format!("getPid returned {v:?}")),
        )
    })
}

async fn register_publisher(shared: &Shared, t: &PubTopic) -> Result<(), NodeError> {
    shared
        .master(
            "registerPublisher",
            vec![
                t.topic.as_str().into(),
                t.ty.into(),
                shared.api_uri().into(),
            ],
        )
        .await
        .map(drop)
}

async fn register_subscriber(shared: &Arc<Shared>, t: &Arc<SubTopic>) -> Result<(), NodeError> {
    let v = shared
        .master(
            "registerSubscriber",
            vec![
                t.topic.as_str().into(),
                t.ty.into(),
                shared.api_uri().into(),
            ],
        )
        .await?;
    update_publishers(shared, t, v.as_strings().unwrap_or_default());
    Ok(())
}

/// Connects to new publishers of `t`, drops those no longer listed.
fn update_publishers(shared: &Arc<Shared>, t: &Arc<SubTopic>, publishers: Vec<String>) {
    let mut conns = lock(&t.conns);
    conns.retain(|uri, h| {
        let keep = publishers.contains(uri) && !h.is_finished();
        if !keep {
            h.abort();
        }
        keep
    });
    for uri in publishers {
        if let std::collections::hash_map::Entry::Vacant(e) = conns.entry(uri) {
            let uri = e.key().clone();
            e.insert(tokio::spawn(subscription_link(
                Arc::clone(shared),
                Arc::clone(t),
                uri,
            )));
        }
    }
}

async fn watch_master(shared: Arc<Shared>, mut pid: i32) {
    let mut lost = false;
    loop {
        tokio::time::sleep(MASTER_POLL).await;
        match master_pid(&shared).await {
            Ok(p) => {
                if lost || p != pid {
                    let restarted = p != pid;
                    pid = p;
                    if reregister(&shared).await.is_ok() {
                        lost = false;
                        shared.event(if restarted {
                            NodeEvent::MasterRestarted
                        } else {
                            NodeEvent::MasterBack
                        });
                        tracing::warn!(
                            master = %shared.master_uri,
                            "ROS master {}: registrations renewed",
                            if restarted { "restarted" } else { "is back" }
                        );
                    }
                }
            }
            Err(e) => {
                if !lost {
                    lost = true;
                    tracing::warn!(master = %shared.master_uri, "ROS master lost: {e}");
                    shared.event(NodeEvent::MasterLost(e.to_string()));
                }
            }
        }
    }
}

async fn reregister(shared: &Arc<Shared>) -> Result<(), NodeError> {
    let pubs: Vec<Arc<PubTopic>> = lock(&shared.pubs).values().cloned().collect();
    let subs: Vec<Arc<SubTopic>> = lock(&shared.subs).values().cloned().collect();
    for p in pubs {
        register_publisher(shared, &p).await?;
    }
    for s in subs {
        register_subscriber(shared, &s).await?;
    }
    Ok(())
}

async fn serve_xmlrpc(listener: TcpListener, shared: Arc<Shared>) {
    loop {
        let Ok((stream, from)) = listener.accept().await else {
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        let shared = Arc::clone(&shared);
        tokio::spawn(async move {
            let peer = from.to_string();
            let r = tokio::time::timeout(XMLRPC_TIMEOUT, serve_one(stream, &shared)).await;
            let err = match r {
                Ok(Ok(())) => return,
                Ok(Err(e)) => e.to_string(),
                Err(_) => "timed out".to_owned(),
            };
            shared.counters.bad_peers.fetch_add(1, Ordering::Relaxed);
            tracing::debug!(%peer, "ROS slave API: {err}");
        });
    }
}

async fn serve_one(mut s: TcpStream, shared: &Arc<Shared>) -> Result<(), NodeError> {
    let peer = s.peer_addr().map(|a| a.to_string()).unwrap_or_default();
    let req = read_http(&mut s, &peer).await?;
    let body = match req
        .body_text()
        .and_then(xmlrpc::decode_call)
        .map_err(|e| NodeError::proto(&peer, e))
    {
        Ok((method, params)) => {
            shared
                .counters
                .xmlrpc_served
                .fetch_add(1, Ordering::Relaxed);
            match slave_method(shared, &method, &params) {
                Ok(v) => xmlrpc::encode_response(&v),
                Err(msg) => xmlrpc::encode_fault(-1, &msg),
            }
        }
        Err(e) => xmlrpc::encode_fault(-1, &e.to_string()),
    };
    s.write_all(&http::encode_response(200, "OK", &body))
        .await
        .map_err(|e| NodeError::io(&peer, e))?;
    let _ = s.shutdown().await;
    Ok(())
}

fn slave_method(shared: &Arc<Shared>, method: &str, params: &[Value]) -> Result<Value, String> {
    let str_at = |i: usize| params.get(i).and_then(Value::as_str).unwrap_or_default();
    Ok(match method {
        "getPid" => xmlrpc::ros_reply(1, "", Value::Int(std::process::id() as i32)),
        "getMasterUri" => xmlrpc::ros_reply(1, "", shared.master_uri.as_str().into()),
        "getBusStats" => xmlrpc::ros_reply(
            1,
            "",
            Value::Array(vec![
                Value::Array(vec![]),
                Value::Array(vec![]),
                Value::Array(vec![]),
            ]),
        ),
        "getBusInfo" => xmlrpc::ros_reply(1, "", Value::Array(vec![])),
        "shutdown" => {
            tracing::warn!(
                "ROS slave API: shutdown requested by {} (ignored)",
                str_at(0)
            );
            xmlrpc::ros_reply(1, "", Value::Int(0))
        }
        "paramUpdate" => xmlrpc::ros_reply(1, "", Value::Int(0)),
        "getPublications" => {
            let v = lock(&shared.pubs)
                .values()
                .map(|t| Value::Array(vec![t.topic.as_str().into(), t.ty.into()]))
                .collect();
            xmlrpc::ros_reply(1, "", Value::Array(v))
        }
        "getSubscriptions" => {
            let v = lock(&shared.subs)
                .values()
                .map(|t| Value::Array(vec![t.topic.as_str().into(), t.ty.into()]))
                .collect();
            xmlrpc::ros_reply(1, "", Value::Array(v))
        }
        "publisherUpdate" => {
            let topic = str_at(1);
            let list = params
                .get(2)
                .and_then(Value::as_strings)
                .ok_or("publisherUpdate: publishers must be a list of strings")?;
            let sub = lock(&shared.subs).get(topic).cloned();
            if let Some(t) = sub {
                update_publishers(shared, &t, list);
            }
            xmlrpc::ros_reply(1, "", Value::Int(0))
        }
        "requestTopic" => {
            let topic = str_at(1);
            if !lock(&shared.pubs).contains_key(topic) {
                return Ok(xmlrpc::ros_reply(
                    -1,
                    &format!("not a publisher of {topic}"),
                    Value::Int(0),
                ));
            }
            let tcpros = params.get(2).and_then(Value::as_array).is_some_and(|ps| {
                ps.iter().any(|p| {
                    p.as_array().and_then(|a| a.first()).and_then(Value::as_str) == Some("TCPROS")
                })
            });
            if !tcpros {
                return Ok(xmlrpc::ros_reply(
                    0,
                    "only TCPROS is supported",
                    Value::Int(0),
                ));
            }
            let port = *lock(&shared.tcpros_port);
            xmlrpc::ros_reply(
                1,
                "ready",
                Value::Array(vec![
                    "TCPROS".into(),
                    shared.advertise_host.as_str().into(),
                    Value::Int(i32::from(port)),
                ]),
            )
        }
        other => return Err(format!("unknown method {other}")),
    })
}

/// Reads one length-prefixed frame within `limit` (the header) using `dec`.
async fn read_frame(
    s: &mut TcpStream,
    dec: &mut FrameDecoder,
    peer: &str,
    first_byte_timeout: Option<Duration>,
) -> Result<Option<Vec<u8>>, NodeError> {
    let mut buf = [0u8; 4096];
    loop {
        if let Some(f) = dec.next_frame().map_err(|e| NodeError::proto(peer, e))? {
            return Ok(Some(f));
        }
        let limit = if dec.is_partial() {
            Some(MID_MESSAGE_TIMEOUT)
        } else {
            first_byte_timeout
        };
        let n = match limit {
            Some(l) => tokio::time::timeout(l, s.read(&mut buf))
                .await
                .map_err(|_| {
                    NodeError::Timeout(if dec.is_partial() {
                        format!("{peer} stopped mid-message ({} bytes)", dec.buffered())
                    } else {
                        format!("header from {peer}")
                    })
                })?,
            None => s.read(&mut buf).await,
        }
        .map_err(|e| NodeError::io(peer, e))?;
        if n == 0 {
            if dec.is_partial() {
                return Err(NodeError::proto(
                    peer,
                    Ros1Error::Truncated {
                        what: "TCPROS frame at end of stream",
                        need: 1,
                    },
                ));
            }
            return Ok(None);
        }
        dec.extend(buf.get(..n).unwrap_or_default());
    }
}

async fn serve_tcpros(listener: TcpListener, shared: Arc<Shared>) {
    loop {
        let Ok((stream, from)) = listener.accept().await else {
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        let shared = Arc::clone(&shared);
        tokio::spawn(async move {
            if let Err(e) = publisher_link(stream, from, &shared).await {
                shared.counters.bad_peers.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(%from, "TCPROS publisher link: {e}");
            }
        });
    }
}

async fn publisher_link(
    mut s: TcpStream,
    from: SocketAddr,
    shared: &Arc<Shared>,
) -> Result<(), NodeError> {
    let peer = from.to_string();
    let tap = shared.tap.as_ref();
    let mut dec = FrameDecoder::new(MAX_HEADER_LEN);
    let Some(h) = read_frame(&mut s, &mut dec, &peer, Some(HEADER_TIMEOUT)).await? else {
        return Ok(());
    };
    tap_frame(tap, TapDirection::Rx, TapTransport::Tcp, Some(from), &h);
    let refuse = async |s: &mut TcpStream, topic: &str, reason: String| {
        let b = error_header(&reason);
        tap_frame(tap, TapDirection::Tx, TapTransport::Tcp, Some(from), &b);
        let _ = s.write_all(&b).await;
        let _ = s.shutdown().await;
        shared.event(NodeEvent::Refused {
            topic: topic.to_owned(),
            reason: reason.clone(),
        });
        NodeError::proto(&peer, Ros1Error::PeerError(reason))
    };
    let header = match ConnectionHeader::decode(&h) {
        Ok(h) => h,
        Err(e) => return Err(refuse(&mut s, "", format!("bad connection header: {e}")).await),
    };
    let topic = header.get("topic").unwrap_or_default().to_owned();
    let Some(t) = lock(&shared.pubs).get(&topic).cloned() else {
        return Err(refuse(&mut s, &topic, format!("no publication of {topic:?} here")).await);
    };
    if let Err(e) = header.check_md5_type(t.md5, t.ty) {
        // As rospy: an error header naming both sums, then close.
        return Err(refuse(&mut s, &topic, format!("{e}")).await);
    }
    let _ = s.set_nodelay(true);
    let reply = ConnectionHeader::from_pairs([
        ("callerid", shared.name.as_str()),
        ("topic", t.topic.as_str()),
        ("md5sum", t.md5),
        ("type", t.ty),
        ("message_definition", t.definition),
        ("latching", if t.latched { "1" } else { "0" }),
    ])
    .encode();
    s.write_all(&reply)
        .await
        .map_err(|e| NodeError::io(&peer, e))?;
    tap_frame(tap, TapDirection::Tx, TapTransport::Tcp, Some(from), &reply);
    let (tx, mut rx) = mpsc::channel::<Arc<Vec<u8>>>(QUEUE_FRAMES);
    if let Some(l) = lock(&t.latest).clone() {
        let _ = tx.try_send(l);
    }
    lock(&t.conns).push(tx);
    shared.event(NodeEvent::SubscriberConnected {
        topic: topic.clone(),
        callerid: header.get("callerid").unwrap_or_default().to_owned(),
    });
    let (mut rd, mut wr) = s.into_split();
    let mut sink = [0u8; 256];
    loop {
        tokio::select! {
            f = rx.recv() => {
                let Some(f) = f else { return Ok(()) };
                tokio::time::timeout(WRITE_TIMEOUT, wr.write_all(&f))
                    .await
                    .map_err(|_| NodeError::Timeout(format!("subscriber {peer} of {topic} not reading")))?
                    .map_err(|e| NodeError::io(&peer, e))?;
                shared.counters.frames_out.fetch_add(1, Ordering::Relaxed);
                tap_frame(tap, TapDirection::Tx, TapTransport::Tcp, Some(from), f.get(4..).unwrap_or_default());
            }
            n = rd.read(&mut sink) => {
                // Subscribers send nothing after the header: EOF or an error ends the link.
                match n {
                    Ok(0) | Err(_) => return Ok(()),
                    Ok(_) => {}
                }
            }
        }
    }
}

/// One subscription's link to one publisher: requestTopic, connect, handshake, read; on a
/// failure it reports, waits and tries again until the publisher is no longer listed (then
/// the task is aborted).
async fn subscription_link(shared: Arc<Shared>, t: Arc<SubTopic>, publisher: String) {
    let mut backoff = Duration::from_millis(100);
    loop {
        let r = subscription_once(&shared, &t, &publisher).await;
        let reason = match r {
            Ok(()) => "publisher closed the connection".to_owned(),
            Err(e) => {
                shared.counters.bad_peers.fetch_add(1, Ordering::Relaxed);
                e.to_string()
            }
        };
        tracing::warn!(topic = %t.topic, %publisher, "ROS subscription link ended: {reason}");
        shared.event(NodeEvent::PublisherLost {
            topic: t.topic.clone(),
            publisher: publisher.clone(),
            reason,
        });
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(Duration::from_secs(2));
    }
}

async fn subscription_once(
    shared: &Arc<Shared>,
    t: &Arc<SubTopic>,
    publisher: &str,
) -> Result<(), NodeError> {
    let tap = shared.tap.as_ref();
    let proto = Value::Array(vec![Value::Array(vec!["TCPROS".into()])]);
    let v = ros_call(
        publisher,
        "requestTopic",
        &[shared.name.as_str().into(), t.topic.as_str().into(), proto],
        tap,
    )
    .await?;
    let bad = || {
        NodeError::proto(
            publisher,
            Ros1Error::Xml(format!("requestTopic returned {v:?}")),
        )
    };
    let a = v.as_array().ok_or_else(bad)?;
    let (host, port) = match a {
        [Value::String(p), Value::String(h), Value::Int(port)] if p == "TCPROS" => {
            (h.clone(), u16::try_from(*port).map_err(|_| bad())?)
        }
        _ => return Err(bad()),
    };
    let addr = format!("{host}:{port}");
    let mut s = tokio::time::timeout(HEADER_TIMEOUT, TcpStream::connect(addr.as_str()))
        .await
        .map_err(|_| NodeError::Timeout(format!("connect to {addr}")))?
        .map_err(|e| NodeError::io(&addr, e))?;
    let _ = s.set_nodelay(true);
    let from = s.peer_addr().ok();
    let header = ConnectionHeader::from_pairs([
        ("callerid", shared.name.as_str()),
        ("topic", t.topic.as_str()),
        ("md5sum", t.md5),
        ("type", t.ty),
        ("message_definition", t.definition),
        ("tcp_nodelay", "1"),
    ])
    .encode();
    s.write_all(&header)
        .await
        .map_err(|e| NodeError::io(&addr, e))?;
    tap_frame(tap, TapDirection::Tx, TapTransport::Tcp, from, &header);
    let mut dec = FrameDecoder::new(MAX_HEADER_LEN);
    let Some(h) = read_frame(&mut s, &mut dec, &addr, Some(HEADER_TIMEOUT)).await? else {
        return Err(NodeError::proto(
            &addr,
            Ros1Error::Truncated {
                what: "connection header",
                need: 4,
            },
        ));
    };
    tap_frame(tap, TapDirection::Rx, TapTransport::Tcp, from, &h);
    let reply = ConnectionHeader::decode(&h).map_err(|e| NodeError::proto(&addr, e))?;
    reply
        .check_error()
        .map_err(|e| NodeError::proto(&addr, e))?;
    reply
        .check_md5_type(t.md5, t.ty)
        .map_err(|e| NodeError::proto(&addr, e))?;
    shared.event(NodeEvent::PublisherConnected {
        topic: t.topic.clone(),
        publisher: publisher.to_owned(),
    });
    dec.set_max(MAX_FRAME_LEN);
    loop {
        let Some(body) = read_frame(&mut s, &mut dec, &addr, None).await? else {
            return Ok(());
        };
        tap_frame(tap, TapDirection::Rx, TapTransport::Tcp, from, &body);
        shared.counters.frames_in.fetch_add(1, Ordering::Relaxed);
        let m = Incoming {
            body,
            mono_ns: mono_ns(),
        };
        if t.tx.try_send(m).is_err() {
            shared
                .counters
                .frames_skipped
                .fetch_add(1, Ordering::Relaxed);
        }
    }
}
