//! The thread that writes a recording's file: encoding stays with the run,
//! the writing (MCAP records, indexes, CRCs, the file system) overlaps with it.
//!
//! Log times never decrease in file order, though the runs of several
//! estimators come one after another, each from t = 0: a run that is not the
//! last goes to a spool (an anonymous temporary file next to the recording:
//! channel, log time, bytes per message), and the messages of the last run
//! are written interleaved with the spooled ones, each spooled message just
//! before the first later one (at equal times the earlier runs first). Memory
//! stays one message per spool; the spooled runs are read once, in order.
//! Sequence numbers count each channel's messages in file order.

use super::{err, mcap_err};
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc;

/// The MCAP writer of a recording.
pub type McapWriter = mcap::Writer<BufWriter<File>>;

/// Steps of messages the writer thread may be behind before a step waits.
pub const BATCHES: usize = 4;

/// Buffer size of a spool, writing and reading.
const SPOOL_BUFFER: usize = 1 << 16;

/// One step's messages: their bytes back to back, and per message its MCAP
/// channel, log time and end offset in `data`.
#[derive(Default)]
pub struct Batch {
    /// The messages' bytes.
    pub data: Vec<u8>,
    /// (channel, log time, end in `data`) per message.
    pub msgs: Vec<(u16, u64, usize)>,
    /// The run the messages belong to (0, 1, … in the order the runs start).
    pub run: usize,
    /// Whether the run is spooled (a later run follows in the same file).
    pub spool: bool,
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

/// A spooled message: channel, log time, bytes.
struct Msg {
    channel: u16,
    ns: u64,
    data: Vec<u8>,
}

/// A spooled run: written while it runs (with its run number), then read
/// back in order.
enum Spool {
    Writing(usize, BufWriter<File>),
    /// The reader and its next message; none when all is written.
    Reading(Option<(BufReader<File>, Msg)>),
}

/// Bytes of a spool record before the message: channel (u16), log time
/// (u64), length (u32), little endian.
const SPOOL_HEAD: usize = 14;

/// The next message of a spool, none at its end.
fn next_msg(r: &mut BufReader<File>) -> std::io::Result<Option<Msg>> {
    let mut head = [0u8; SPOOL_HEAD];
    match r.read_exact(&mut head) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let channel = u16::from_le_bytes([head[0], head[1]]);
    let ns = u64::from_le_bytes(head[2..10].try_into().expect("8 bytes"));
    let len = u32::from_le_bytes(head[10..14].try_into().expect("4 bytes")) as usize;
    let mut data = vec![0; len];
    r.read_exact(&mut data)?;
    Ok(Some(Msg { channel, ns, data }))
}

/// The file being written and the spooled runs.
struct Sink {
    w: McapWriter,
    path: PathBuf,
    /// The next sequence number of each MCAP channel (index: id).
    seq: Vec<u32>,
    spools: Vec<Spool>,
}

impl Sink {
    fn write(&mut self, channel_id: u16, ns: u64, data: &[u8]) -> Result<(), String> {
        let c = channel_id as usize;
        if self.seq.len() <= c {
            self.seq.resize(c + 1, 0);
        }
        let sequence = self.seq[c];
        self.seq[c] = sequence.wrapping_add(1);
        let h = MessageHeader {
            channel_id,
            sequence,
            log_time: ns,
            publish_time: ns,
        };
        self.w
            .write_to_known_channel(&h, data)
            .map_err(|e| mcap_err(&self.path, e))
    }

    /// Appends the messages of `b` to its run's spool (a new one for a new run).
    fn spool(&mut self, b: &Batch) -> Result<(), String> {
        let new = !matches!(self.spools.last(), Some(Spool::Writing(r, _)) if *r == b.run);
        if new {
            let dir = match self.path.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => PathBuf::from("."),
            };
            let f = tempfile::tempfile_in(&dir).map_err(|e| {
                err(
                    &self.path,
                    format!("a spool file in {}: {e}", dir.display()),
                )
            })?;
            self.spools.push(Spool::Writing(
                b.run,
                BufWriter::with_capacity(SPOOL_BUFFER, f),
            ));
        }
        let Some(Spool::Writing(_, out)) = self.spools.last_mut() else {
            unreachable!("pushed above");
        };
        let mut start = 0;
        let mut res = Ok(());
        for &(channel, ns, end) in &b.msgs {
            let data = &b.data[start..end];
            res = res
                .and_then(|()| out.write_all(&channel.to_le_bytes()))
                .and_then(|()| out.write_all(&ns.to_le_bytes()))
                .and_then(|()| out.write_all(&(data.len() as u32).to_le_bytes()))
                .and_then(|()| out.write_all(data));
            start = end;
        }
        res.map_err(|e| err(&self.path, format!("spooling: {e}")))
    }

    /// Turns every spool still being written into one being read.
    fn rewind(&mut self) -> Result<(), String> {
        for s in &mut self.spools {
            if !matches!(s, Spool::Writing(..)) {
                continue;
            }
            let Spool::Writing(_, out) = std::mem::replace(s, Spool::Reading(None)) else {
                unreachable!("matched above");
            };
            let spool_err = |e: std::io::Error| err(&self.path, format!("spooling: {e}"));
            let mut f = out.into_inner().map_err(|e| spool_err(e.into_error()))?;
            f.rewind().map_err(spool_err)?;
            let mut r = BufReader::with_capacity(SPOOL_BUFFER, f);
            let head = next_msg(&mut r).map_err(spool_err)?;
            *s = Spool::Reading(head.map(|m| (r, m)));
        }
        Ok(())
    }

    /// Writes the spooled messages with log time ≤ `limit`, in log-time order
    /// (equal times: the earlier run first).
    fn drain(&mut self, limit: u64) -> Result<(), String> {
        loop {
            let mut pick: Option<(usize, u64)> = None;
            for (i, s) in self.spools.iter().enumerate() {
                if let Spool::Reading(Some((_, m))) = s {
                    if m.ns <= limit && pick.is_none_or(|(_, t)| m.ns < t) {
                        pick = Some((i, m.ns));
                    }
                }
            }
            let Some((i, _)) = pick else {
                return Ok(());
            };
            let Spool::Reading(slot) = &mut self.spools[i] else {
                unreachable!("picked a spool being read");
            };
            let (mut r, m) = slot.take().expect("picked a message");
            let next =
                next_msg(&mut r).map_err(|e| err(&self.path, format!("reading a spool: {e}")))?;
            *slot = next.map(|n| (r, n));
            self.write(m.channel, m.ns, &m.data)?;
        }
    }

    /// Writes the messages of `b`: spooled, or interleaved with the spooled runs.
    fn batch(&mut self, b: &Batch) -> Result<(), String> {
        if b.spool {
            return self.spool(b);
        }
        self.rewind()?;
        let mut start = 0;
        for &(channel, ns, end) in &b.msgs {
            self.drain(ns)?;
            self.write(channel, ns, &b.data[start..end])?;
            start = end;
        }
        Ok(())
    }

    /// Writes what is left in the spools.
    fn finish(&mut self) -> Result<(), String> {
        self.rewind()?;
        self.drain(u64::MAX)
    }
}

impl WriterThread {
    /// Moves `w` to a new thread.
    pub fn start(w: McapWriter, path: PathBuf) -> Result<Self, String> {
        let (tx, rx) = mpsc::sync_channel::<Cmd>(BATCHES);
        let (back_tx, back) = mpsc::channel::<Batch>();
        let shown = path.clone();
        let handle = std::thread::Builder::new()
            .name("etfc-mcap".into())
            .spawn(move || {
                let mut sink = Sink {
                    w,
                    path,
                    seq: Vec::new(),
                    spools: Vec::new(),
                };
                let mut error = None;
                for cmd in rx {
                    match cmd {
                        Cmd::Batch(mut b) => {
                            if error.is_none() {
                                error = sink.batch(&b).err();
                            }
                            b.data.clear();
                            b.msgs.clear();
                            let _ = back_tx.send(b);
                        }
                        Cmd::Channel(schema, topic, reply) => {
                            let r = sink
                                .w
                                .add_channel(schema, &topic, super::ENCODING, &BTreeMap::new())
                                .map_err(|e| mcap_err(&sink.path, e));
                            let _ = reply.send(r);
                        }
                    }
                }
                if error.is_none() {
                    error = sink.finish().err();
                }
                (sink.w, error)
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

    /// Waits for the thread to write what it was given (and what is left of
    /// the spooled runs); the writer back.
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A batch of run `run` with one message per time in `times` on `channel`
    /// (its bytes: run and time).
    fn batch(run: usize, spool: bool, channel: u16, times: &[u64]) -> Batch {
        let mut b = Batch {
            run,
            spool,
            ..Batch::default()
        };
        for &t in times {
            b.data.extend_from_slice(&[run as u8, t as u8]);
            b.msgs.push((channel, t, b.data.len()));
        }
        b
    }

    /// Two spooled runs (the first longer than the last) and a direct one:
    /// the file holds every message once, in log-time order, at equal times
    /// in run order, with sequence numbers counting per channel.
    #[test]
    fn spooled_runs_interleave_in_log_time_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.mcap");
        let file = BufWriter::new(File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(64))
            .create(file)
            .unwrap();
        let ch: Vec<u16> = (0..3)
            .map(|r| {
                w.add_channel(0, &format!("/run{r}"), "raw", &BTreeMap::new())
                    .unwrap()
            })
            .collect();
        let mut sink = Sink {
            w,
            path: path.clone(),
            seq: Vec::new(),
            spools: Vec::new(),
        };
        // Run 0 in two batches (steps), run 1 in one, run 2 direct.
        sink.batch(&batch(0, true, ch[0], &[0, 10])).unwrap();
        sink.batch(&batch(0, true, ch[0], &[20, 30, 40])).unwrap();
        sink.batch(&batch(1, true, ch[1], &[0, 10, 20])).unwrap();
        sink.batch(&batch(2, false, ch[2], &[0, 10])).unwrap();
        sink.batch(&batch(2, false, ch[2], &[20])).unwrap();
        sink.finish().unwrap();
        sink.w.finish().unwrap();
        drop(sink);
        let bytes = std::fs::read(&path).unwrap();
        let got: Vec<(u64, Vec<u8>, u32)> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.log_time, m.data.to_vec(), m.sequence)
            })
            .collect();
        let mut want = Vec::new();
        for t in [0u64, 10, 20, 30, 40] {
            for (r, last) in [(0u8, 40), (1, 20), (2, 20)] {
                if t <= last {
                    want.push((t, vec![r, t as u8], (t / 10) as u32));
                }
            }
        }
        assert_eq!(got, want);
        // The spools are anonymous files: nothing is left next to the recording.
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1);
    }
}
