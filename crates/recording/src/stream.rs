//! Opening and closing recording streams, and the column writers they use.

use crate::blueprint::{self, Node};
use crate::footer;
use crate::rerun;
use crate::{RecordingError, fail};
use re_log_encoding::ToTransport;
use re_log_types::{BlueprintActivationCommand, SetStoreInfo, StoreInfo, TimeCell, TimePoint};
use re_sdk::external::re_log_encoding;
use rerun::log::{Chunk, ChunkId, LogMsg, RowId};
use rerun::{
    AsComponents, RecordingStreamBuilder, SerializedComponentBatch, SerializedComponentColumn,
    TimeColumn,
};
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// A recording being written: its chunks, built on the calling thread and
/// encoded into the file when it is closed ([`close`]).
///
/// The SDK's `RecordingStream` sends every chunk through a batcher thread
/// and a file-writer thread of its own, and each recording starts both (a
/// blueprint stream a third). For the kick's 100 short recordings that
/// pipeline, not the data, was most of what recording cost; here a chunk
/// is an Arrow batch in a vector until the file is written in one pass.
/// The chunks are the ones the SDK would send: `send_columns` and the
/// `log*` calls build them as the SDK's methods of the same names do.
pub(crate) struct Rec {
    info: StoreInfo,
    chunks: RefCell<Vec<Chunk>>,
    /// The time `log` stamps its row with (`set_time_sequence`, …).
    time: RefCell<TimePoint>,
    /// The blueprint store and its chunks, sent ahead of the data.
    blueprint: RefCell<Option<(StoreInfo, Vec<Chunk>)>>,
}

/// What building a chunk can fail with.
pub(crate) type ChunkError = re_sdk::log::ChunkError;

impl Rec {
    /// A recording of application `app` with id `id` (`blueprint`: its
    /// blueprint store).
    pub(crate) fn new(app: rerun::ApplicationId, id: String, blueprint: bool) -> Self {
        let b = RecordingStreamBuilder::new(app).recording_id(id);
        let b = if blueprint { b.blueprint() } else { b };
        let (_, info, ..) = b.into_args();
        Self {
            info,
            chunks: RefCell::new(Vec::new()),
            time: RefCell::new(TimePoint::default()),
            blueprint: RefCell::new(None),
        }
    }

    fn push(&self, chunk: Chunk) {
        self.chunks.borrow_mut().push(chunk);
    }

    /// Columns of `entity` at the times of `indexes` (as the SDK's `send_columns`).
    pub(crate) fn send_columns(
        &self,
        entity: impl Into<rerun::EntityPath>,
        indexes: impl IntoIterator<Item = TimeColumn>,
        columns: impl IntoIterator<Item = SerializedComponentColumn>,
    ) -> Result<(), ChunkError> {
        let indexes = indexes
            .into_iter()
            .map(|col| (*col.timeline().name(), col))
            .collect();
        let components = columns
            .into_iter()
            .map(|c| (c.descriptor, c.list_array))
            .collect();
        let chunk = Chunk::from_auto_row_ids(ChunkId::new(), entity.into(), indexes, components)?;
        self.push(chunk);
        Ok(())
    }

    /// One row of `entity`, static or at the current time.
    pub(crate) fn log_serialized_batches(
        &self,
        entity: impl Into<rerun::EntityPath>,
        static_: bool,
        batches: impl IntoIterator<Item = SerializedComponentBatch>,
    ) -> Result<(), ChunkError> {
        let time = if static_ {
            TimePoint::default()
        } else {
            self.time.borrow().clone()
        };
        let chunk = Chunk::builder(entity)
            .with_serialized_batches(RowId::new(), time, batches)
            .build()?;
        self.push(chunk);
        Ok(())
    }

    /// A static row of `entity`.
    pub(crate) fn log_static(
        &self,
        entity: impl Into<rerun::EntityPath>,
        archetype: &(impl AsComponents + ?Sized),
    ) -> Result<(), ChunkError> {
        self.log_serialized_batches(entity, true, archetype.as_serialized_batches())
    }

    /// A row of `entity` at the current time.
    pub(crate) fn log(
        &self,
        entity: impl Into<rerun::EntityPath>,
        archetype: &(impl AsComponents + ?Sized),
    ) -> Result<(), ChunkError> {
        self.log_serialized_batches(entity, false, archetype.as_serialized_batches())
    }

    /// The name the viewer lists the recording by.
    pub(crate) fn send_recording_name(&self, name: String) -> Result<(), ChunkError> {
        self.log_static(
            rerun::EntityPath::properties(),
            &rerun::RecordingInfo::update_fields().with_name(name),
        )
    }

    /// A recording property (shown in the viewer's recording panel).
    pub(crate) fn send_property(
        &self,
        name: &str,
        values: &(impl AsComponents + ?Sized),
    ) -> Result<(), ChunkError> {
        self.log_static(
            rerun::EntityPath::properties().join(&rerun::EntityPath::from(name)),
            values,
        )
    }

    pub(crate) fn set_time_sequence(&self, timeline: &'static str, value: i64) {
        self.time
            .borrow_mut()
            .insert_cell(timeline, TimeCell::from_sequence(value));
    }

    pub(crate) fn set_duration_secs(&self, timeline: &'static str, secs: f64) {
        if let Ok(d) = std::time::Duration::try_from_secs_f64(secs) {
            self.time.borrow_mut().insert_cell(timeline, d);
        }
    }

    pub(crate) fn reset_time(&self) {
        *self.time.borrow_mut() = TimePoint::default();
    }

    /// Makes `blueprint` this recording's active and default blueprint.
    pub(crate) fn set_blueprint(&self, blueprint: Rec) {
        *self.blueprint.borrow_mut() = Some((blueprint.info, blueprint.chunks.into_inner()));
    }
}

pub(crate) fn open(
    path: &Path,
    app: &str,
    id: &str,
    layout: Option<&Node>,
) -> Result<Rec, RecordingError> {
    let app_id = rerun::ApplicationId::try_new(app).map_err(|e| fail(path, e))?;
    let rec = Rec::new(app_id, id.to_string(), false);
    if let Some(root) = layout {
        blueprint::send(&rec, path, app, id, root)?;
    }
    Ok(rec)
}

/// A transport-level (encoded) message of an `.rrd` stream.
type Encoded = re_protos::log_msg::v1alpha1::log_msg::Msg;

/// The compression of every message in estlab's files (the SDK's file sink's).
const COMPRESSION: re_log_encoding::rrd::Compression = re_log_encoding::rrd::Compression::LZ4;

/// One-row chunks already encoded, by store kind and entity, with the
/// chunk they encode.
///
/// A run's recording holds some 50 one-row chunks that are the same in
/// every run of an experiment: the series' styles, the experiment file,
/// the resolved configuration, most of the blueprint. Encoding a chunk
/// (its Arrow IPC schema and data, LZ4, and the SDK parsing the batch
/// back to tell whether it is static) costs about the same whatever its
/// size, so those chunks were half of what writing a recording cost. A
/// chunk whose entity, timelines and components equal a cached chunk's
/// is written as that chunk's encoding, under its own recording's store
/// id: the same bytes the SDK would write for it but the (time-based)
/// chunk and row ids, which are then shared by the recordings of one
/// experiment, each in its own store.
///
/// It also holds what the footers of those recordings share
/// ([`footer::Shared`]).
#[derive(Default)]
pub struct EncodedChunks {
    chunks: Mutex<HashMap<(bool, rerun::EntityPath), Cached>>,
    footer: footer::Shared,
}

/// A cached chunk, its encoding, and the batch its manifest entry is made of.
type Cached = (Chunk, Encoded, Batch);

/// A chunk as the RRD manifest reads it (the Sorbet batch of its columns).
type Batch = re_sorbet::ChunkBatch;

impl EncodedChunks {
    /// The encoding of `chunk` in store `store` (`blueprint`: a blueprint store),
    /// and the batch of the chunk those bytes encode, for the file's manifest:
    /// `chunk` itself, or the cached chunk equal to it but for its
    /// (time-based) chunk and row ids, which the manifest must name.
    fn encode(
        &self,
        store: &re_log_types::StoreId,
        blueprint: bool,
        chunk: &Chunk,
    ) -> Result<(Encoded, Chunk, Batch), String> {
        let fresh = || {
            let batch = chunk.to_chunk_batch().map_err(|e| e.to_string())?;
            Ok((encode_chunk(store, chunk, &batch)?, chunk.clone(), batch))
        };
        if chunk.num_rows() != 1 {
            return fresh();
        }
        let key = (blueprint, chunk.entity_path().clone());
        let hit = {
            let cache = self.chunks.lock().unwrap_or_else(|p| p.into_inner());
            cache.get(&key).and_then(|(c, m, b)| {
                (c.timelines() == chunk.timelines() && c.components() == chunk.components())
                    .then(|| (m.clone(), c.clone(), b.clone()))
            })
        };
        let msg = match hit {
            Some((mut m, c, b)) => {
                if let Encoded::ArrowMsg(a) = &mut m {
                    a.store_id = Some(store.clone().into());
                }
                (m, c, b)
            }
            None => {
                let (m, c, b) = fresh()?;
                self.chunks
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .insert(key, (c.clone(), m.clone(), b.clone()));
                (m, c, b)
            }
        };
        Ok(msg)
    }
}

/// What an encoded chunk's Arrow IPC stream holds beyond its arrays' buffers:
/// the schema and record batch messages' flatbuffers and the end marker.
const IPC_HEADROOM: usize = 16 << 10;

/// A chunk as the transport message the SDK's encoder would make of it
/// (`LogMsg::to_transport` with LZ4): its Arrow IPC stream, LZ4-compressed
/// as one block, with its store, id and whether it is static.
///
/// Two steps differ, for speed, not in what they produce. The block is
/// compressed by the reference C implementation (the `lz4` crate, which
/// polars builds already) instead of `lz4_flex`'s safe encoder: the same
/// format, which either decodes, in about a quarter fewer instructions
/// (callgrind, a kick run's recording: 9.6 M against 12.5 M). And the
/// chunk is known to be static or not here, where the SDK parses the batch
/// it just made back into a chunk to find out. The test below decodes both
/// encodings of the same chunks and compares them.
fn encode_chunk(
    store: &re_log_types::StoreId,
    chunk: &Chunk,
    batch: &Batch,
) -> Result<Encoded, String> {
    use re_protos::common::v1alpha1::Compression;
    use re_protos::log_msg::v1alpha1::{ArrowMsg, Encoding};
    use re_sdk::external::re_log_types::external::arrow::array::RecordBatch;
    use re_sdk::external::re_log_types::external::arrow::ipc::writer::StreamWriter;
    let record = RecordBatch::from(batch);
    // Room for the stream at once (its buffers, padded, and the schema and
    // message headers), so the writer does not grow it buffer by buffer.
    let mut ipc = Vec::with_capacity(record.get_array_memory_size() + IPC_HEADROOM);
    {
        let mut w =
            StreamWriter::try_new(&mut ipc, record.schema_ref()).map_err(|e| e.to_string())?;
        w.write(&record).map_err(|e| e.to_string())?;
        w.finish().map_err(|e| e.to_string())?;
    }
    let payload = lz4::block::compress(&ipc, None, false).map_err(|e| e.to_string())?;
    Ok(Encoded::ArrowMsg(ArrowMsg {
        store_id: Some(store.clone().into()),
        chunk_id: Some(chunk.id().as_tuid().into()),
        compression: Compression::Lz4 as i32,
        uncompressed_size: ipc.len() as u64,
        encoding: Encoding::ArrowIpc as i32,
        payload: payload.into(),
        is_static: Some(chunk.is_static()),
    }))
}

/// The messages of a recording in the order the SDK's file sink writes
/// them: the store, its blueprint (store, chunks, activation), its chunks.
/// Each data message comes with its store and the chunk it encodes (and
/// that chunk's batch), which the RRD footer's manifest indexes.
type Message = (Encoded, Option<(re_log_types::StoreId, Chunk, Batch)>);

fn messages(rec: &Rec, cache: &EncodedChunks) -> Result<Vec<Message>, String> {
    let store = |info: &StoreInfo| {
        LogMsg::SetStoreInfo(SetStoreInfo {
            row_id: *RowId::new(),
            info: info.clone(),
        })
        .to_transport(COMPRESSION)
        .map(|m| (m, None))
        .map_err(|e| e.to_string())
    };
    let chunk = |store: &re_log_types::StoreId, blueprint: bool, c: &Chunk| {
        cache
            .encode(store, blueprint, c)
            .map(|(m, c, b)| (m, Some((store.clone(), c, b))))
    };
    let mut out = vec![store(&rec.info)?];
    if let Some((info, chunks)) = &*rec.blueprint.borrow() {
        out.push(store(info)?);
        for c in chunks {
            out.push(chunk(&info.store_id, true, c)?);
        }
        out.push((
            LogMsg::BlueprintActivationCommand(BlueprintActivationCommand {
                blueprint_id: info.store_id.clone(),
                make_active: true,
                make_default: true,
            })
            .to_transport(COMPRESSION)
            .map_err(|e| e.to_string())?,
            None,
        ));
    }
    for c in rec.chunks.borrow().iter() {
        out.push(chunk(&rec.info.store_id, false, c)?);
    }
    Ok(out)
}

/// Writes a recording to `path` (and streams it to a listening viewer when
/// `live`), reusing the encodings in `cache`. The file is complete before
/// anything is streamed, and a viewer that is missing, leaves or stops
/// reading never hangs the experiment ([`stream_live`]).
///
/// The file is a standard `.rrd`: it ends with the RRD footer, one manifest
/// per store indexing its chunks (what `rerun rrd verify` checks and
/// `RrdReader(path).store()` needs). The messages are the cached encodings
/// (`EncodedChunks`), so the encoder's own footer, which it can only build
/// from messages it encodes itself, is turned off, and the same manifests
/// are built here from the chunks those encodings stand for ([`footer`]).
pub(crate) fn close(
    rec: Rec,
    path: &Path,
    live: bool,
    cache: &EncodedChunks,
) -> Result<(), RecordingError> {
    let msgs = messages(&rec, cache).map_err(|e| fail(path, e))?;
    write_file(&msgs, path, cache)?;
    drop(msgs);
    if live {
        // One live stream at a time (run recordings are written on several
        // threads, the summary on the main one), so a viewer that stops
        // taking data costs one wait, not one per stream in flight.
        let _one = LIVE_STREAM.lock().unwrap_or_else(|e| e.into_inner());
        if !VIEWER_STUCK.load(Ordering::Relaxed) && viewer_listening() {
            stream_live(rec, path)?;
        }
    }
    Ok(())
}

/// Writes the file of a recording's messages `msgs`: the stream header,
/// the messages, and the footer indexing their chunks.
fn write_file(msgs: &[Message], path: &Path, cache: &EncodedChunks) -> Result<(), RecordingError> {
    use re_log_encoding::{Encoder, EncodingOptions};
    // The file is made in memory and written in one call: a recording is
    // some 0.5 MB, written by a few hundred calls through a buffer before.
    let size: usize = msgs
        .iter()
        .map(|(m, _)| match m {
            Encoded::ArrowMsg(a) => a.payload.len() + 256,
            _ => 1024,
        })
        .sum();
    let mut enc = Encoder::new_eager(
        re_build_info::CrateVersion::LOCAL,
        EncodingOptions::PROTOBUF_COMPRESSED,
        Vec::with_capacity(size + (256 << 10)),
    )
    .map_err(|e| fail(path, e))?;
    // One manifest per store, in the order the stores' chunks first come.
    let mut manifests: Vec<(re_log_types::StoreId, footer::Manifest<'_>)> = Vec::new();
    for (msg, chunk) in msgs {
        // SAFETY: the contract is that the message respects the encoder's
        // settings. Every message here was encoded with `COMPRESSION`, the
        // compression of `PROTOBUF_COMPRESSED`. This turns the encoder's own
        // footer off; the manifests are built here instead, from the chunks
        // the messages encode, with the spans the encoder reports.
        #[allow(unsafe_code)]
        let (span, uncompressed) =
            unsafe { enc.append_transport_without_footer(msg) }.map_err(|e| fail(path, e))?;
        if let Some((store, chunk, batch)) = chunk {
            let at = match manifests.iter().position(|(s, _)| s == store) {
                Some(i) => i,
                None => {
                    manifests.push((store.clone(), footer::Manifest::default()));
                    manifests.len() - 1
                }
            };
            manifests[at]
                .1
                .append(chunk, batch, span, uncompressed)
                .map_err(|e| fail(path, e))?;
        }
    }
    // The encoder, its own footer off, writes nothing more: the footer
    // follows its last message.
    let mut bytes = enc.into_inner().map_err(|e| fail(path, e))?;
    let end = bytes.len() as u64;
    footer::write(&mut bytes, end, manifests, &cache.footer).map_err(|e| fail(path, e))?;
    std::fs::write(path, &bytes).map_err(|e| fail(path, e))
}

/// Held while a recording streams to the viewer.
static LIVE_STREAM: Mutex<()> = Mutex::new(());

/// Set once a viewer has not taken a live recording within [`LIVE_WAIT`]:
/// this process's later recordings go to their files only.
static VIEWER_STUCK: AtomicBool = AtomicBool::new(false);

/// How long a live recording may take to reach the viewer.
const LIVE_WAIT: std::time::Duration = std::time::Duration::from_secs(15);

/// Sends a written recording to the viewer listening on the default port,
/// from a thread of its own. The SDK's gRPC sink can block for good: its
/// stream's drop waits for a viewer that froze, or that accepted the
/// connection and never answered (tests/live_viewer.rs). So this waits at
/// most [`LIVE_WAIT`] and then leaves the thread behind (holding that
/// recording until the process exits, which ends the thread), says so, and
/// streams nothing more. `path` is where the file is being staged: errors
/// name it, as every writer's do; the notice names the recording.
fn stream_live(rec: Rec, path: &Path) -> Result<(), RecordingError> {
    use std::sync::mpsc::RecvTimeoutError;
    let (done, finished) = std::sync::mpsc::channel();
    let at = path.to_path_buf();
    let id = rec.info.recording_id().to_string();
    std::thread::Builder::new()
        .name("estlab-live".into())
        .spawn(move || {
            let _ = done.send(send_to_viewer(rec, &at));
        })
        .map_err(|e| fail(path, e))?;
    let why = match finished.recv_timeout(LIVE_WAIT) {
        Ok(sent) => return sent,
        Err(RecvTimeoutError::Timeout) => {
            format!("did not take it within {} s", LIVE_WAIT.as_secs())
        }
        Err(RecvTimeoutError::Disconnected) => {
            "lost it: the stream's thread ended without a result".to_string()
        }
    };
    VIEWER_STUCK.store(true, Ordering::Relaxed);
    eprintln!(
        "estlab: live recording {id}: the Rerun viewer at {} {why}; its file is written, and the rest of the recordings go to their files only",
        rerun::DEFAULT_CONNECT_URL,
    );
    Ok(())
}

/// The live stream itself: the blueprint, then the chunks, flushed for at
/// most 10 s.
fn send_to_viewer(rec: Rec, path: &Path) -> Result<(), RecordingError> {
    let live = RecordingStreamBuilder::new(rec.info.application_id().clone())
        .recording_id(rec.info.recording_id().clone())
        .set_sinks(vec![
            Box::new(rerun::sink::GrpcSink::default()) as Box<dyn rerun::sink::LogSink>
        ])
        .map_err(|e| fail(path, e))?;
    live.set_log_time_enabled(false);
    live.set_log_tick_enabled(false);
    if let Some((info, chunks)) = rec.blueprint.into_inner() {
        let mut msgs = vec![LogMsg::SetStoreInfo(SetStoreInfo {
            row_id: *RowId::new(),
            info: info.clone(),
        })];
        for c in &chunks {
            msgs.push(LogMsg::ArrowMsg(
                info.store_id.clone(),
                c.to_arrow_msg().map_err(|e| fail(path, e))?,
            ));
        }
        live.send_blueprint(
            msgs,
            BlueprintActivationCommand {
                blueprint_id: info.store_id,
                make_active: true,
                make_default: true,
            },
        );
    }
    live.send_chunks(rec.chunks.into_inner());
    let _ = live.flush_with_timeout(std::time::Duration::from_secs(10));
    Ok(())
}

/// Whether something listens on the viewer's port (`DEFAULT_SERVER_PORT` on
/// this machine). The SDK's gRPC sink, given no server, never lets its stream
/// be dropped (the process hung at the end of the first live recording), so a
/// live recording without a viewer is written to its file only.
pub(crate) fn viewer_listening() -> bool {
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], rerun::DEFAULT_SERVER_PORT));
    std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_millis(500)).is_ok()
}

/// Starts a Rerun viewer for `--live` if the `rerun` binary is on PATH (one that
/// is already listening is reused). Returns what happened, for the user.
pub fn spawn_viewer() -> String {
    let spawned = rerun::spawn(&rerun::SpawnOptions::default());
    match (spawned, viewer_listening()) {
        (_, true) => format!(
            "streaming to the Rerun viewer at {}",
            rerun::DEFAULT_CONNECT_URL
        ),
        (Ok(_), false) => format!(
            "the Rerun viewer started but does not listen at {}: writing the recordings to their files only",
            rerun::DEFAULT_CONNECT_URL
        ),
        (Err(e), false) => format!(
            "could not start a Rerun viewer ({e}) and none listens at {}: writing the recordings to their files only (install one with `pip install rerun-sdk==0.36.3`)",
            rerun::DEFAULT_CONNECT_URL
        ),
    }
}

pub(crate) struct Writer<'a> {
    pub(crate) rec: &'a Rec,
    pub(crate) path: &'a Path,
}

impl Writer<'_> {
    pub(crate) fn times(&self, steps: &[i64], dt: f64) -> [TimeColumn; 2] {
        [
            TimeColumn::new_sequence("step", steps.iter().copied()),
            TimeColumn::new_duration_secs("sim_time", steps.iter().map(|k| *k as f64 * dt)),
        ]
    }

    /// `values[row]` has the same width on every row; logged as multi-value scalars.
    pub(crate) fn scalars(
        &self,
        entity: &str,
        steps: &[i64],
        dt: f64,
        width: usize,
        values: Vec<f64>,
    ) -> Result<(), RecordingError> {
        let col =
            crate::columns::scalars(values, width, steps.len()).map_err(|e| fail(self.path, e))?;
        self.rec
            .send_columns(entity, self.times(steps, dt), [col])
            .map_err(|e| fail(self.path, e))
    }

    pub(crate) fn lines_style(
        &self,
        entity: &str,
        names: &[String],
        colors: Vec<rerun::Color>,
        widths: Vec<f32>,
    ) -> Result<(), RecordingError> {
        self.rec
            .log_static(
                entity,
                &rerun::SeriesLines::new()
                    .with_names(names.iter().map(String::as_str))
                    .with_colors(colors)
                    .with_widths(widths),
            )
            .map_err(|e| fail(self.path, e))
    }

    pub(crate) fn style(
        &self,
        entity: &str,
        archetype: &dyn rerun::AsComponents,
    ) -> Result<(), RecordingError> {
        self.rec
            .log_static(entity, archetype)
            .map_err(|e| fail(self.path, e))
    }

    pub(crate) fn points_style(
        &self,
        entity: &str,
        names: &[String],
        colors: Vec<rerun::Color>,
        sizes: Vec<f32>,
    ) -> Result<(), RecordingError> {
        self.rec
            .log_static(
                entity,
                &rerun::SeriesPoints::new()
                    .with_names(names.iter().map(String::as_str))
                    .with_colors(colors)
                    .with_marker_sizes(sizes),
            )
            .map_err(|e| fail(self.path, e))
    }
}

pub(crate) fn steps_of(n: usize) -> Vec<i64> {
    (0..n as i64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use re_log_encoding::external::lz4_flex;

    /// A chunk's encoding here and the SDK's hold the same Arrow IPC bytes
    /// and the same fields.
    #[test]
    fn chunks_encode_as_the_sdk_encodes_them() {
        let app = rerun::ApplicationId::try_new("estlab-test").unwrap();
        let rec = Rec::new(app, "test-run".into(), false);
        rec.send_columns(
            "theta",
            [TimeColumn::new_sequence("step", 0..4)],
            [
                crate::columns::scalars(vec![1.0, 2.0, f64::NAN, 4.0, 5.0, 6.0, 7.0, 8.0], 2, 4)
                    .unwrap(),
            ],
        )
        .unwrap();
        rec.log_static(
            "about/run",
            &rerun::TextDocument::from_markdown("**seed 1**"),
        )
        .unwrap();
        let store = rec.info.store_id.clone();
        for chunk in rec.chunks.borrow().iter() {
            let ours = encode_chunk(&store, chunk, &chunk.to_chunk_batch().unwrap()).unwrap();
            let sdk = LogMsg::ArrowMsg(store.clone(), chunk.to_arrow_msg().unwrap())
                .to_transport(COMPRESSION)
                .unwrap();
            let (Encoded::ArrowMsg(ours), Encoded::ArrowMsg(sdk)) = (ours, sdk) else {
                panic!("not Arrow messages");
            };
            let ipc = |m: &re_protos::log_msg::v1alpha1::ArrowMsg| {
                lz4_flex::block::decompress(&m.payload, m.uncompressed_size as usize).unwrap()
            };
            assert_eq!(ipc(&ours), ipc(&sdk));
            assert_eq!(ours.is_static, Some(chunk.is_static()));
            let blank = |mut m: re_protos::log_msg::v1alpha1::ArrowMsg| {
                m.payload = Default::default();
                m
            };
            assert_eq!(blank(ours), blank(sdk));
        }
    }

    /// The footer written here decodes to the manifests the SDK's own
    /// builder makes of the same messages, store by store: for a recording
    /// with a blueprint, static and temporal chunks on two timelines and a
    /// sparse component, and for a second one, whose footer reuses the
    /// encodings the first one's made but for a column that holds no value
    /// there (a Sorbet schema of its own). Both files are the SDK encoder's
    /// up to the footer, which starts where the SDK's does.
    #[test]
    fn the_footer_holds_the_manifests_the_sdk_builds() {
        use re_log_encoding::rrd::{Decodable as _, StreamFooter};
        use re_log_encoding::{Encoder, EncodingOptions, RrdManifestBuilder, ToApplication as _};
        let cache = EncodedChunks::default();
        let dir = std::env::temp_dir().join(format!("estlab-footer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (n, run) in ["run-1", "run-2"].into_iter().enumerate() {
            let app = rerun::ApplicationId::try_new("estlab-test").unwrap();
            let rec = Rec::new(app.clone(), run.into(), false);
            let layout = Rec::new(app, run.into(), true);
            layout
                .log_static("container/a", &rerun::TextDocument::new("layout"))
                .unwrap();
            rec.set_blueprint(layout);
            rec.log_static("about/run", &rerun::TextDocument::from_markdown(run))
                .unwrap();
            let secs = [0.0, 0.1, 0.2, 0.3 + n as f64];
            rec.send_columns(
                "theta",
                [
                    TimeColumn::new_sequence("step", 0..4),
                    TimeColumn::new_duration_secs("sim_time", secs),
                ],
                [crate::columns::scalars(vec![1.0, 2.0, 3.0, 4.0], 1, 4).unwrap()],
            )
            .unwrap();
            // Two rows, the second without positions: a sparse column.
            let at = |k: i64| {
                let mut t = TimePoint::default();
                t.insert_cell("step", TimeCell::from_sequence(k));
                t
            };
            let sparse = Chunk::builder("phase/ukf")
                .with_serialized_batches(
                    RowId::new(),
                    at(1),
                    rerun::Points2D::new([[0.0f32, 1.0]])
                        .with_radii([0.5f32])
                        .as_serialized_batches(),
                )
                .with_serialized_batches(
                    RowId::new(),
                    at(3),
                    rerun::Points2D::update_fields()
                        .with_radii([0.7f32])
                        .as_serialized_batches(),
                )
                .build()
                .unwrap();
            rec.push(sparse);
            rec.set_time_sequence("step", 2);
            // In the second run an empty batch: a column that holds no value
            // (a Sorbet schema of its own).
            let marker: &[[f32; 2]] = if n == 0 { &[[1.0, 2.0]] } else { &[] };
            rec.log("marker", &rerun::Points2D::new(marker.iter().copied()))
                .unwrap();

            let msgs = messages(&rec, &cache).unwrap();
            let mut enc = Encoder::new_eager(
                re_build_info::CrateVersion::LOCAL,
                EncodingOptions::PROTOBUF_COMPRESSED,
                Vec::new(),
            )
            .unwrap();
            let mut sdk: HashMap<re_log_types::StoreId, RrdManifestBuilder> = HashMap::new();
            for (msg, chunk) in &msgs {
                // SAFETY: the messages are encoded with the encoder's compression.
                #[allow(unsafe_code)]
                let (span, uncompressed) =
                    unsafe { enc.append_transport_without_footer(msg) }.unwrap();
                if let Some((store, _, batch)) = chunk {
                    sdk.entry(store.clone())
                        .or_default()
                        .append(batch, span, uncompressed)
                        .unwrap();
                }
            }
            let footer = re_log_encoding::RrdFooter {
                manifests: sdk
                    .into_iter()
                    .map(|(store, b)| (store.clone(), b.build(store).unwrap()))
                    .collect(),
            };
            // SAFETY: the SDK's own manifests of the messages just written.
            #[allow(unsafe_code)]
            unsafe { enc.finish_with_custom_footer(&footer) }.unwrap();
            let theirs_bytes = enc.into_inner().unwrap();

            let path = dir.join(format!("{run}.rrd"));
            write_file(&msgs, &path, &cache).unwrap();
            let ours_bytes = std::fs::read(&path).unwrap();
            // Where a file's footer starts (after its end-of-stream header)
            // and what it decodes to.
            let decode = |bytes: &[u8]| {
                let tail = &bytes[bytes.len() - StreamFooter::ENCODED_SIZE_BYTES..];
                let entry = &StreamFooter::from_rrd_bytes(tail).unwrap().entries[0];
                let span = entry.rrd_footer_byte_span_from_start_excluding_header;
                let footer = re_protos::log_msg::v1alpha1::RrdFooter::from_rrd_bytes(
                    &bytes[span.start as usize..span.end() as usize],
                )
                .unwrap()
                .to_application(())
                .unwrap();
                (span.start as usize, footer)
            };
            let ((at, ours), (at_theirs, theirs)) = (decode(&ours_bytes), decode(&theirs_bytes));
            assert_eq!(at, at_theirs, "{run}: the footer's place");
            let messages_end = at - re_log_encoding::rrd::MessageHeader::ENCODED_SIZE_BYTES;
            assert!(
                ours_bytes[..messages_end] == theirs_bytes[..messages_end],
                "{run}: the messages"
            );
            assert_eq!(
                ours.manifests.len(),
                2,
                "{run}: a recording and a blueprint"
            );
            for (store, expected) in &theirs.manifests {
                let got = &ours.manifests[store];
                assert!(got.data == expected.data, "{run}: the table of {store:?}");
                assert!(got == expected, "{run}: the manifest of {store:?}");
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A one-row chunk equal to one already encoded reuses its encoding
    /// under the new store; a different one is encoded afresh.
    #[test]
    fn shared_chunks_are_encoded_once_per_content() {
        let cache = EncodedChunks::default();
        let app = rerun::ApplicationId::try_new("estlab-test").unwrap();
        let doc = |text: &str, run: &str| {
            let rec = Rec::new(app.clone(), run.into(), false);
            rec.log_static("about/config", &rerun::TextDocument::new(text))
                .unwrap();
            let chunk = rec.chunks.borrow()[0].clone();
            (rec.info.store_id.clone(), chunk)
        };
        let payload = |m: &Encoded| match m {
            Encoded::ArrowMsg(a) => (a.payload.clone(), a.store_id.clone()),
            _ => panic!("not an Arrow message"),
        };
        let (s1, c1) = doc("same", "run-1");
        let (s2, c2) = doc("same", "run-2");
        let (s3, c3) = doc("other", "run-3");
        let (m1, k1, e1) = cache.encode(&s1, false, &c1).unwrap();
        let (m2, k2, e2) = cache.encode(&s2, false, &c2).unwrap();
        let (m3, k3, e3) = cache.encode(&s3, false, &c3).unwrap();
        let ((p1, id1), (p2, id2), (p3, _)) = (payload(&m1), payload(&m2), payload(&m3));
        assert_eq!(p1, p2, "equal content: the first encoding reused");
        // The chunk a reused encoding stands for, which the footer's manifest
        // names, is the one that was encoded, not the new one with its own ids.
        assert_eq!(
            (e1.chunk_id(), e2.chunk_id(), e3.chunk_id()),
            (c1.id(), c1.id(), c3.id())
        );
        assert_eq!((k1.id(), k2.id(), k3.id()), (c1.id(), c1.id(), c3.id()));
        assert_eq!((id1, id2), (Some(s1.into()), Some(s2.into())));
        assert_ne!(p1, p3, "other content: encoded afresh");
    }
}
