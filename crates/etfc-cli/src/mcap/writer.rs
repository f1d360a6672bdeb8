//! The thread that writes a recording's file: encoding stays with the run,
//! the writing (MCAP records, indexes, CRCs, the file system) overlaps with it.

use super::err;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

/// The MCAP writer of a recording.
pub type McapWriter = mcap::Writer<BufWriter<File>>;

/// Steps of messages the writer thread may be behind before a step waits.
pub const BATCHES: usize = 4;

/// One step's messages: their bytes back to back, and per message its MCAP
/// channel, sequence number, log time and end offset in `data`.
#[derive(Default)]
pub struct Batch {
    /// The messages' bytes.
    pub data: Vec<u8>,
    /// (channel, sequence, log time, end in `data`) per message.
    pub msgs: Vec<(u16, u32, u64, usize)>,
}

enum Cmd {
    Batch(Batch),
    /// Adds a channel (schema id, topic) and answers its MCAP id.
    Channel(u16, String, mpsc::Sender<Result<u16, String>>),
}

/// The writer thread and its queues.
pub struct WriterThread {
    tx: mpsc::SyncSender<Cmd>,
    /// Emptied batches coming back, so a step allocates nothing.
    back: mpsc::Receiver<Batch>,
    handle: std::thread::JoinHandle<(McapWriter, Option<String>)>,
}

/// Writes the messages of `b` to `w`; the first error.
fn write_batch(w: &mut McapWriter, b: &Batch, path: &Path) -> Result<(), String> {
    let mut start = 0;
    for &(channel_id, sequence, ns, end) in &b.msgs {
        let h = MessageHeader {
            channel_id,
            sequence,
            log_time: ns,
            publish_time: ns,
        };
        w.write_to_known_channel(&h, &b.data[start..end])
            .map_err(|e| err(path, e))?;
        start = end;
    }
    Ok(())
}

impl WriterThread {
    /// Moves `w` to a new thread.
    pub fn start(mut w: McapWriter, path: PathBuf) -> Result<Self, String> {
        let (tx, rx) = mpsc::sync_channel::<Cmd>(BATCHES);
        let (back_tx, back) = mpsc::channel::<Batch>();
        let shown = path.clone();
        let handle = std::thread::Builder::new()
            .name("etfc-mcap".into())
            .spawn(move || {
                let mut error = None;
                for cmd in rx {
                    match cmd {
                        Cmd::Batch(mut b) => {
                            if error.is_none() {
                                error = write_batch(&mut w, &b, &path).err();
                            }
                            b.data.clear();
                            b.msgs.clear();
                            let _ = back_tx.send(b);
                        }
                        Cmd::Channel(schema, topic, reply) => {
                            let r = w
                                .add_channel(schema, &topic, super::ENCODING, &BTreeMap::new())
                                .map_err(|e| err(&path, e));
                            let _ = reply.send(r);
                        }
                    }
                }
                (w, error)
            })
            .map_err(|e| err(&shown, format!("starting the writer thread: {e}")))?;
        Ok(WriterThread { tx, back, handle })
    }

    /// Hands `b` to the thread (waiting only when it is [`BATCHES`] behind);
    /// an emptied batch to fill next.
    pub fn send(&mut self, b: Batch) -> Result<Batch, ()> {
        let next = self.back.try_recv().unwrap_or_default();
        self.tx.send(Cmd::Batch(b)).map_err(|_| ())?;
        Ok(next)
    }

    /// Adds a channel on the thread's writer; its MCAP id.
    pub fn add_channel(&self, schema: u16, topic: &str, path: &Path) -> Result<u16, String> {
        let (reply, answer) = mpsc::channel();
        self.tx
            .send(Cmd::Channel(schema, topic.to_string(), reply))
            .map_err(|_| err(path, "the writer thread ended"))?;
        answer
            .recv()
            .map_err(|_| err(path, "the writer thread ended"))?
    }

    /// Waits for the thread to write what it was given; the writer back.
    pub fn join(self, path: &Path) -> Result<McapWriter, String> {
        drop(self.tx);
        let (w, error) = self
            .handle
            .join()
            .map_err(|_| err(path, "the writer thread panicked"))?;
        match error {
            Some(e) => Err(e),
            None => Ok(w),
        }
    }
}
