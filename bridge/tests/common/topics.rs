//! A capture's messages by topic, for tests that check channels message by message
//! (`#[path = "common/topics.rs"] mod topics;`).

use std::collections::BTreeMap;

use prost::Message;

/// Every message of the MCAP file in `bytes`, grouped by topic, in file order.
pub fn messages(bytes: &[u8]) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut out: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone())
            .or_default()
            .push(m.data.into_owned());
    }
    out
}

/// The messages of `topic` decoded as `M` (panics when the channel is missing).
pub fn decoded<M: Message + Default>(all: &BTreeMap<String, Vec<Vec<u8>>>, topic: &str) -> Vec<M> {
    all.get(topic)
        .unwrap_or_else(|| panic!("no channel {topic}"))
        .iter()
        .map(|d| M::decode(&d[..]).unwrap())
        .collect()
}
