//! Reading an MCAP session log (`--log`) back into memory.
//!
//! Its messages are JSON objects whose fields the commands read as numbers
//! (`t_s`, `strain_pct`, ...). Each topic keeps every message's top-level
//! fields as a key number and a value, one flat array for the whole topic:
//! about 16 bytes a field, where a `serde_json::Value` per message took
//! some 850 bytes a sample (`sma characterize` of a million samples: 850 MB
//! at its peak, 143 MB now).

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

use serde::de::{Deserialize, Deserializer, IgnoredAny, MapAccess, SeqAccess, Visitor};

use crate::error::CliError;

/// One message of a log.
#[derive(Clone, Copy)]
pub struct Msg<'a> {
    topic: &'a Topic,
    i: usize,
}

impl Msg<'_> {
    /// A numeric field (NaN if missing or not a number; of a key given
    /// twice, the last).
    pub fn f64(&self, key: &str) -> f64 {
        let t = self.topic;
        let Some(&id) = t.ids.get(key) else {
            return f64::NAN;
        };
        let end = t.starts.get(self.i + 1).copied().unwrap_or(t.keys.len());
        let fields = t.starts[self.i]..end;
        t.keys[fields.clone()]
            .iter()
            .rposition(|&k| k == id)
            .map_or(f64::NAN, |j| t.values[fields.start + j])
    }
}

/// The messages of one topic.
#[derive(Default)]
struct Topic {
    /// The number of each key seen.
    ids: HashMap<String, usize>,
    /// Every message's fields, one message after the other: key number...
    keys: Vec<usize>,
    /// ... and value (NaN where it is not a number).
    values: Vec<f64>,
    /// Where each message's fields begin in `keys` and `values`.
    starts: Vec<usize>,
}

impl Topic {
    fn push(&mut self, fields: Fields<'_>) {
        self.starts.push(self.keys.len());
        for (key, value) in fields.0 {
            let id = match self.ids.get(key.as_ref()) {
                Some(&id) => id,
                None => {
                    let id = self.ids.len();
                    self.ids.insert(key.into_owned(), id);
                    id
                }
            };
            self.keys.push(id);
            self.values.push(value);
        }
    }
}

/// A message's top-level fields, numbers as they are and anything else NaN.
struct Fields<'de>(Vec<(Cow<'de, str>, f64)>);

impl<'de> Deserialize<'de> for Fields<'de> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Object;
        impl<'de> Visitor<'de> for Object {
            type Value = Fields<'de>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut fields = Vec::with_capacity(map.size_hint().unwrap_or(8));
                while let Some(Key(key)) = map.next_key()? {
                    let Number(value) = map.next_value()?;
                    fields.push((key, value));
                }
                Ok(Fields(fields))
            }
        }
        d.deserialize_map(Object)
    }
}

/// A key, borrowed from the message where it has no escapes.
struct Key<'de>(Cow<'de, str>);

impl<'de> Deserialize<'de> for Key<'de> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Text;
        impl<'de> Visitor<'de> for Text {
            type Value = Key<'de>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a string")
            }
            fn visit_borrowed_str<E>(self, v: &'de str) -> Result<Self::Value, E> {
                Ok(Key(Cow::Borrowed(v)))
            }
            fn visit_str<E>(self, v: &str) -> Result<Self::Value, E> {
                Ok(Key(Cow::Owned(v.to_owned())))
            }
        }
        d.deserialize_str(Text)
    }
}

/// A field's value as a number: what `serde_json::Value::as_f64` gives,
/// NaN for a string, a boolean, null, an array or an object (each read
/// through and dropped).
struct Number(f64);

impl<'de> Deserialize<'de> for Number {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Any;
        impl<'de> Visitor<'de> for Any {
            type Value = Number;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON value")
            }
            fn visit_f64<E>(self, v: f64) -> Result<Number, E> {
                Ok(Number(v))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_bool<E>(self, _: bool) -> Result<Number, E> {
                Ok(Number(f64::NAN))
            }
            fn visit_str<E>(self, _: &str) -> Result<Number, E> {
                Ok(Number(f64::NAN))
            }
            fn visit_unit<E>(self) -> Result<Number, E> {
                Ok(Number(f64::NAN))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Number, A::Error> {
                while seq.next_element::<IgnoredAny>()?.is_some() {}
                Ok(Number(f64::NAN))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Number, A::Error> {
                while map.next_entry::<IgnoredAny, IgnoredAny>()?.is_some() {}
                Ok(Number(f64::NAN))
            }
        }
        d.deserialize_any(Any)
    }
}

/// A whole log in memory.
pub struct SessionLog {
    by_topic: HashMap<String, Topic>,
    attachments: HashMap<String, Vec<u8>>,
}

fn bad(path: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::Usage(format!("{}: not a readable MCAP log: {e}", path.display()))
}

/// Largest decompressed chunk read, bytes (64 MiB; `sma` writes chunks of
/// at most [`crate::log::CHUNK_SIZE`]).
const MAX_DECOMPRESSED_CHUNK: usize = 64 << 20;

/// What a scan of a log found besides its messages.
struct Scan {
    messages: usize,
    last_t_s: f64,
    footer: bool,
    /// Why the scan stopped early, if it did.
    stopped: Option<String>,
    /// Whether it stopped because the file ends inside a record.
    cut: bool,
}

impl SessionLog {
    /// Reads every message of `path`, in file order.
    ///
    /// A log without its summary and footer (its session was killed) or
    /// with a damaged record is read up to its last whole record, and a
    /// warning on standard error says how much was recovered:
    /// `log.mcap: truncated (no summary); recovered 1234 messages up to
    /// t = 56.0 s`. Record lengths are checked against the file size (a
    /// decompressed chunk's against 64 MiB) before anything is allocated
    /// for them, so a corrupted length is an error, never a huge allocation.
    /// Only the messages of whole chunks, their CRC checked, are read. A log with no whole message at all is an
    /// error.
    pub fn read(path: &Path) -> Result<Self, CliError> {
        use mcap::records::Record;
        use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

        let bytes =
            std::fs::read(path).map_err(|e| CliError::Usage(format!("{}: {e}", path.display())))?;
        let total = bytes.len();
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_end_magic(true)
                .with_prevalidate_chunk_crcs(true)
                // A record is never longer than the file, except a chunk
                // once decompressed: bounded, never a corrupt length's.
                .with_record_length_limit(total.max(MAX_DECOMPRESSED_CHUNK)),
        );
        let mut log = Self {
            by_topic: HashMap::new(),
            attachments: HashMap::new(),
        };
        let mut channels: HashMap<u16, String> = HashMap::new();
        let mut scan = Scan {
            messages: 0,
            last_t_s: 0.0,
            footer: false,
            stopped: None,
            cut: false,
        };
        let mut fed = 0usize;
        while let Some(event) = reader.next_event() {
            let record = match event {
                Ok(LinearReadEvent::ReadRequest(n)) => {
                    let n = n.min(total - fed);
                    reader.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                    reader.notify_read(n);
                    fed += n;
                    continue;
                }
                Ok(LinearReadEvent::Record { opcode, data }) => mcap::parse_record(opcode, data),
                Err(e) => Err(e),
            };
            match record {
                Ok(Record::Channel(c)) => {
                    channels.insert(c.id, c.topic);
                }
                Ok(Record::Message { header, data }) => {
                    let Some(topic) = channels.get(&header.channel_id) else {
                        scan.stopped = Some(format!(
                            "a message on unknown channel {}",
                            header.channel_id
                        ));
                        break;
                    };
                    let fields: Fields = serde_json::from_slice(&data)
                        .map_err(|e| bad(path, format!("{topic}: {e}")))?;
                    match log.by_topic.get_mut(topic) {
                        Some(t) => t.push(fields),
                        None => log.by_topic.entry(topic.clone()).or_default().push(fields),
                    }
                    scan.messages += 1;
                    scan.last_t_s = scan.last_t_s.max(header.log_time as f64 * 1e-9);
                }
                Ok(Record::Attachment { header, data, .. }) => {
                    log.attachments.insert(header.name, data.into_owned());
                }
                Ok(Record::Footer(_)) => scan.footer = true,
                Ok(_) => {}
                Err(e) => {
                    scan.cut = matches!(e, mcap::McapError::UnexpectedEof) && fed == total;
                    scan.stopped = Some(format!("near byte {fed} of {total}: {e}"));
                    break;
                }
            }
        }
        if scan.messages == 0 && (scan.stopped.is_some() || !scan.footer) {
            return Err(bad(
                path,
                scan.stopped
                    .unwrap_or_else(|| "truncated before its first message".into()),
            ));
        }
        let damage = match &scan.stopped {
            None if scan.footer => None,
            _ if scan.cut || scan.stopped.is_none() => Some("truncated (no summary)".to_string()),
            Some(e) => Some(format!("damaged ({e})")),
            None => None,
        };
        if let Some(damage) = damage {
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr(),
                "warning: {}: {damage}; recovered {} messages up to t = {:.1} s",
                path.display(),
                scan.messages,
                scan.last_t_s
            );
        }
        Ok(log)
    }

    /// The messages of `topic`, in log order.
    pub fn messages(&self, topic: &str) -> impl Iterator<Item = Msg<'_>> {
        self.by_topic
            .get(topic)
            .into_iter()
            .flat_map(|t| (0..t.starts.len()).map(move |i| Msg { topic: t, i }))
    }

    /// The data of attachment `name`.
    pub fn attachment(&self, name: &str) -> Option<Vec<u8>> {
        self.attachments.get(name).cloned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An MCAP log of `messages` on topic `/t`, as `sma` writes them.
    fn log_of(messages: &[&str]) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("log.mcap");
        let file = std::fs::File::create(&path).expect("create");
        let mut w = mcap::WriteOptions::new()
            .create(std::io::BufWriter::new(file))
            .expect("writer");
        let channel = w
            .add_channel(0, "/t", "json", &std::collections::BTreeMap::new())
            .expect("channel");
        for (i, m) in messages.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            };
            w.write_to_known_channel(&header, m.as_bytes())
                .expect("message");
        }
        w.finish().expect("finish");
        (dir, path)
    }

    /// Each field reads as `serde_json::Value::as_f64` of the message read
    /// whole would give, which is what the log kept before.
    #[test]
    fn fields_read_as_the_message_parsed_whole_would_give() {
        let messages = [
            r#"{"t_s": 0.5, "n": 3, "neg": -2, "big": 18446744073709551615}"#,
            r#"{"t_s": 1e300, "s": "text", "b": true, "z": null, "a": [1, {"t_s": 9}], "o": {"t_s": 7}}"#,
            r#"{"t_s": 1, "t_s": 2, "esc\u0061ped": 4}"#,
            r#"{}"#,
            r#"{"only_here": 6}"#,
        ];
        let (_dir, path) = log_of(&messages);
        let log = SessionLog::read(&path).expect("read");
        let keys = [
            "t_s",
            "n",
            "neg",
            "big",
            "s",
            "b",
            "z",
            "a",
            "o",
            "escaped",
            "only_here",
            "nowhere",
        ];
        let read: Vec<Msg<'_>> = log.messages("/t").collect();
        assert_eq!(read.len(), messages.len());
        for (m, text) in read.iter().zip(messages) {
            let whole: serde_json::Value = serde_json::from_str(text).expect("json");
            for key in keys {
                let want = whole.get(key).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
                let got = m.f64(key);
                assert!(
                    got == want || (got.is_nan() && want.is_nan()),
                    "{key} of {text}: {got} read, {want} by serde_json::Value"
                );
            }
        }
        assert_eq!(read[2].f64("t_s"), 2.0, "of a key given twice, the last");
        assert_eq!(log.messages("/none").count(), 0);
    }

    #[test]
    fn a_message_that_is_not_a_json_object_is_refused_naming_its_topic() {
        for bad in ["[1, 2]", "{\"t_s\": }", "3"] {
            let (_dir, path) = log_of(&["{\"t_s\": 0}", bad]);
            let e = SessionLog::read(&path).err().expect("refused").to_string();
            assert!(e.contains("not a readable MCAP log: /t:"), "{bad}: {e}");
        }
    }
}
