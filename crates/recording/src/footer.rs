//! The RRD footer: one manifest per store, indexing the chunks written
//! before it, written at the transport level with what the recordings of one
//! experiment share encoded once.
//!
//! The SDK's encoder builds the same footer from an application-level
//! [`RrdFooter`](re_log_encoding::RrdFooter)
//! (`Encoder::finish_with_custom_footer`). For the kick's 100 short
//! recordings that took about a third of what writing a recording cost
//! (reports/bench/README.md), almost all of it in work that is the same in
//! every recording of an experiment: the SHA-256 of each store's Sorbet
//! schema and that schema's Arrow IPC encoding, the IPC schema message of
//! each manifest's own table (hundreds of columns), and the SDK's checks of
//! what its builder just built. Here the manifests' rows are made from the
//! chunks themselves, as the SDK's `RrdManifestBuilder` makes them from the
//! chunks' batches ([`Manifest`]); each store's Sorbet schema is built by
//! `re_sorbet`'s `SchemaBuilder`, as the SDK's `build` does, but only for
//! chunk shapes not seen before, and what depends only on a schema is
//! encoded once per schema ([`Shared`]); the footer's frames are written as
//! the encoder writes them. The test
//! `the_footer_holds_the_manifests_the_sdk_builds` (stream.rs) decodes the
//! footer and compares it with the SDK's own footer of the same messages.
//!
//! One difference, in order only: the SDK's Sorbet schema lists its fields
//! in a hash map's order, which changes from one recording to the next;
//! here they are sorted by name (as the schema's SHA-256 is computed), so
//! the footer is the same for the same recording.

use arrow::array::{Array as _, RecordBatch};
use arrow::datatypes::{DataType, Schema, SchemaRef};
use arrow::ipc::writer::{
    DictionaryTracker, IpcDataGenerator, IpcWriteOptions, StreamWriter, write_message,
};
use re_log_encoding::RawRrdManifest;
use re_log_encoding::rrd::{Encodable as _, MessageHeader, MessageKind, StreamFooter};
use re_log_types::{AbsoluteTimeRange, EntityPath, StoreId, TimeInt, Timeline, TimelineName};
use re_protos::common::v1alpha1::{
    Compression, DataframePart, EncoderVersion, Schema as TransportSchema,
};
use re_protos::log_msg::v1alpha1::{RrdFooter, RrdManifest};
use re_sdk::ComponentDescriptor;
use re_sdk::external::re_log_encoding;
use re_sdk::external::re_log_types::external::arrow;
use re_sdk::log::{Chunk, ChunkId};
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

/// What the footers of one experiment's recordings share, encoded once.
#[derive(Default)]
pub(crate) struct Shared {
    /// What a store's chunks make its Sorbet schema of → the schema's
    /// SHA-256 and its transport form (its Arrow IPC stream), fields sorted.
    sorbet: Mutex<HashMap<Vec<Part>, Sorbet>>,
    /// A manifest table's columns → its schema and IPC frames.
    tables: Mutex<HashMap<TableKey, Arc<Table>>>,
}

/// The columns of a manifest's table past its first seven (which every
/// table has): a store's static components, its timelines, and its
/// components on each timeline.
#[derive(PartialEq, Eq, Hash)]
struct TableKey {
    statics: Vec<ComponentDescriptor>,
    temporal: Vec<Timeline>,
    columns: Vec<(Timeline, ComponentDescriptor)>,
}

/// A manifest table's schema, and its Arrow IPC stream's bytes up to the
/// first batch (the schema message) and after the last (the end of stream).
struct Table {
    schema: SchemaRef,
    frames: Frames,
}

/// A Sorbet schema's SHA-256 and its transport form.
type Sorbet = ([u8; 32], TransportSchema);

/// An Arrow IPC stream's bytes before its first batch and after its last.
type Frames = (Vec<u8>, Vec<u8>);

/// One store's manifest as its chunks are written: its rows, made from
/// each chunk as the SDK's `RrdManifestBuilder::append` makes them from the
/// chunk's batch (which it first turns back into a chunk, the most costly
/// step of its own), and what its Sorbet schema is made of.
#[derive(Default)]
pub(crate) struct Manifest<'a> {
    ids: Vec<ChunkId>,
    is_static: Vec<bool>,
    num_rows: Vec<u64>,
    offsets: Vec<u64>,
    sizes: Vec<u64>,
    uncompressed: Vec<u64>,
    entities: Vec<EntityPath>,
    /// Per component of a static chunk.
    statics: BTreeMap<ComponentDescriptor, Index>,
    /// Per timeline, the chunks' time ranges.
    temporal: BTreeMap<TimelineName, (Timeline, Index)>,
    /// Per timeline and component, the component's time ranges and rows.
    columns: BTreeMap<(TimelineName, ComponentDescriptor), (Timeline, Index)>,
    /// What each chunk adds to the store's Sorbet schema, and the batches
    /// the schema is built from when that is new.
    parts: Vec<Part>,
    batches: Vec<&'a re_sorbet::ChunkBatch>,
}

/// One manifest column over the chunks (a time of `TimeInt::STATIC`, which
/// the table holds as null: static, or not in that chunk).
#[derive(Clone, Default)]
struct Index {
    starts: Vec<TimeInt>,
    ends: Vec<TimeInt>,
    has_data: Vec<bool>,
    num_rows: Vec<u64>,
}

impl Index {
    /// The column of `n` chunks before it appeared.
    fn padded(n: usize) -> Self {
        let mut index = Self::default();
        index.extend(n);
        index
    }

    fn extend(&mut self, n: usize) {
        self.starts.extend(std::iter::repeat_n(TimeInt::STATIC, n));
        self.ends.extend(std::iter::repeat_n(TimeInt::STATIC, n));
        self.has_data.extend(std::iter::repeat_n(false, n));
        self.num_rows.extend(std::iter::repeat_n(0, n));
    }

    fn push_range(&mut self, range: AbsoluteTimeRange) {
        let (start, end) = if range == AbsoluteTimeRange::EMPTY {
            (TimeInt::STATIC, TimeInt::STATIC)
        } else {
            (range.min(), range.max())
        };
        self.starts.push(start);
        self.ends.push(end);
    }
}

/// What one chunk adds to its store's Sorbet schema
/// (`re_sorbet::SchemaBuilder::add_chunk`): its entity, whether it is
/// static, its timelines, and each component column's descriptor, Arrow
/// type and whether it holds no value at all. The same parts in the same
/// order make the same schema.
#[derive(Clone, PartialEq, Eq, Hash)]
struct Part {
    entity: EntityPath,
    is_static: bool,
    timelines: Vec<Timeline>,
    components: Vec<(ComponentDescriptor, DataType, bool)>,
}

impl<'a> Manifest<'a> {
    /// Indexes `chunk`, whose batch is `batch`, written at `span` of the
    /// file (its frame header excluded), `uncompressed` bytes decompressed.
    pub(crate) fn append(
        &mut self,
        chunk: &Chunk,
        batch: &'a re_sorbet::ChunkBatch,
        span: re_span::Span<u64>,
        uncompressed: u64,
    ) -> Result<(), String> {
        let before = self.ids.len();
        self.ids.push(chunk.id());
        self.is_static.push(chunk.is_static());
        self.num_rows.push(chunk.num_rows() as u64);
        self.offsets.push(span.start);
        self.sizes.push(span.len);
        self.uncompressed.push(uncompressed);
        self.entities.push(chunk.entity_path().clone());
        let mut timelines: Vec<Timeline> =
            chunk.timelines().values().map(|c| *c.timeline()).collect();
        timelines.sort();
        let mut components: Vec<_> = chunk
            .components()
            .values()
            .map(|c| {
                (
                    c.descriptor.clone(),
                    c.list_array.data_type().clone(),
                    c.list_array.values().is_empty(),
                )
            })
            .collect();
        components.sort_by(|a, b| a.0.cmp(&b.0));
        self.parts.push(Part {
            entity: chunk.entity_path().clone(),
            is_static: chunk.is_static(),
            timelines,
            components,
        });
        self.batches.push(batch);
        if chunk.is_static() {
            for desc in chunk.components().component_descriptors() {
                let index = self
                    .statics
                    .entry(desc.clone())
                    .or_insert_with(|| Index::padded(before));
                index.push_range(AbsoluteTimeRange::EMPTY);
                index.has_data.push(true);
            }
        } else {
            for (name, times) in chunk.timelines() {
                let timeline = *times.timeline();
                let (_, index) = self
                    .temporal
                    .entry(*name)
                    .or_insert_with(|| (timeline, Index::padded(before)));
                index.push_range(times.time_range());
                index.has_data.push(false);
                for (component, range) in times.time_range_per_component(chunk.components()) {
                    let column = chunk.components().get(component).ok_or_else(|| {
                        format!(
                            "chunk {}: no column for its component {component}",
                            chunk.id()
                        )
                    })?;
                    let (_, index) = self
                        .columns
                        .entry((*name, column.descriptor.clone()))
                        .or_insert_with(|| (timeline, Index::padded(before)));
                    index.push_range(range);
                    let list = &column.list_array;
                    index
                        .num_rows
                        .push(list.len().saturating_sub(list.null_count()) as u64);
                    index.has_data.push(true);
                }
            }
        }
        self.pad();
        Ok(())
    }

    /// Every column as long as the chunks (as the SDK pads them).
    fn pad(&mut self) {
        for (_, desc) in self.columns.keys() {
            if !self.statics.contains_key(desc) {
                self.statics.insert(desc.clone(), Index::default());
            }
        }
        let n = self.ids.len();
        for index in self
            .statics
            .values_mut()
            .chain(self.temporal.values_mut().map(|(_, i)| i))
            .chain(self.columns.values_mut().map(|(_, i)| i))
        {
            index.extend(n.saturating_sub(index.has_data.len()));
        }
    }

    /// The manifest's table (`RrdManifestBuilder::into_record_batch`), and
    /// its schema's IPC frames.
    fn table(&self, shared: &Shared) -> Result<(RecordBatch, Arc<Table>), String> {
        use arrow::array::{ArrayRef, BooleanArray, StringArray, UInt64Array};
        use re_log_types::external::re_types_core::Loggable as _;
        let u64s = |v: &[u64]| Arc::new(UInt64Array::from(v.to_vec())) as ArrayRef;
        let bools = |v: &[bool]| Arc::new(BooleanArray::from(v.to_vec())) as ArrayRef;
        let bound = |t: &Timeline, v: &[TimeInt]| {
            t.typ().make_arrow_array_from_time_ints(v.iter().copied())
        };
        let key = TableKey {
            statics: self.statics.keys().cloned().collect(),
            temporal: self.temporal.values().map(|(t, _)| *t).collect(),
            columns: self
                .columns
                .iter()
                .map(|((_, desc), (t, _))| (*t, desc.clone()))
                .collect(),
        };
        let table = shared.table(key)?;
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(StringArray::from_iter_values(
                self.entities.iter().map(|e| e.to_string()),
            )),
            ChunkId::to_arrow(self.ids.iter()).map_err(|e| e.to_string())?,
            bools(&self.is_static),
            u64s(&self.num_rows),
            u64s(&self.offsets),
            u64s(&self.sizes),
            u64s(&self.uncompressed),
        ];
        for index in self.statics.values() {
            columns.push(bools(&index.has_data));
        }
        for (timeline, index) in self.temporal.values() {
            columns.push(bound(timeline, &index.starts));
            columns.push(bound(timeline, &index.ends));
        }
        for (timeline, index) in self.columns.values() {
            columns.push(bound(timeline, &index.starts));
            columns.push(bound(timeline, &index.ends));
            columns.push(u64s(&index.num_rows));
        }
        let batch = RecordBatch::try_new_with_options(
            table.schema.clone(),
            columns,
            &arrow::array::RecordBatchOptions::new().with_row_count(Some(self.ids.len())),
        )
        .map_err(|e| e.to_string())?;
        Ok((batch, table))
    }

    /// The manifest of store `store` as the footer holds it.
    fn into_transport(self, store: &StoreId, shared: &Shared) -> Result<RrdManifest, String> {
        let (sha256, schema) = shared.sorbet(&self.parts, &self.batches)?;
        let (data, table) = self.table(shared)?;
        Ok(RrdManifest {
            store_id: Some(store.clone().into()),
            sorbet_schema: Some(schema),
            sorbet_schema_sha256: Some(sha256.to_vec().into()),
            data: Some(dataframe_part(&data, &table.frames)?),
        })
    }
}

impl Shared {
    /// The SHA-256 and the transport form of the Sorbet schema of the
    /// chunks `batches`, whose parts are `parts`: built by the SDK's
    /// `SchemaBuilder`, its fields sorted by name, once for the same parts.
    fn sorbet(&self, parts: &[Part], batches: &[&re_sorbet::ChunkBatch]) -> Result<Sorbet, String> {
        let cached = self
            .sorbet
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(parts)
            .cloned();
        if let Some(hit) = cached {
            return Ok(hit);
        }
        let mut builder = re_sorbet::SchemaBuilder::new();
        for batch in batches {
            builder.add_chunk(batch);
        }
        let mut fields = builder.build();
        fields.sort();
        let schema = Schema::new(fields);
        let sha256 =
            RawRrdManifest::compute_sorbet_schema_sha256(&schema).map_err(|e| e.to_string())?;
        let transport = TransportSchema::try_from(&schema).map_err(|e| e.to_string())?;
        self.sorbet
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(parts.to_vec(), (sha256, transport.clone()));
        Ok((sha256, transport))
    }

    /// The schema of a manifest table with the columns of `key`, and its IPC
    /// frames.
    fn table(&self, key: TableKey) -> Result<Arc<Table>, String> {
        let cached = self
            .tables
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&key)
            .cloned();
        if let Some(hit) = cached {
            return Ok(hit);
        }
        let mut fields = vec![
            RawRrdManifest::field_chunk_entity_path(),
            RawRrdManifest::field_chunk_id(),
            RawRrdManifest::field_chunk_is_static(),
            RawRrdManifest::field_chunk_num_rows(),
            RawRrdManifest::field_chunk_byte_offset(),
            RawRrdManifest::field_chunk_byte_size(),
            RawRrdManifest::field_chunk_byte_size_uncompressed(),
        ];
        for desc in &key.statics {
            fields.push(RawRrdManifest::field_has_static_data(desc));
        }
        for timeline in &key.temporal {
            fields.push(RawRrdManifest::field_index_start(timeline, None));
            fields.push(RawRrdManifest::field_index_end(timeline, None));
        }
        for (timeline, desc) in &key.columns {
            fields.push(RawRrdManifest::field_index_start(timeline, Some(desc)));
            fields.push(RawRrdManifest::field_index_end(timeline, Some(desc)));
            fields.push(RawRrdManifest::field_index_num_rows(timeline, Some(desc)));
        }
        let schema = Arc::new(Schema::new(fields));
        let mut ipc = Vec::new();
        let mut w = StreamWriter::try_new(&mut ipc, &schema).map_err(|e| e.to_string())?;
        let head = w.get_ref().len();
        w.finish().map_err(|e| e.to_string())?;
        drop(w);
        let tail = ipc.split_off(head);
        let table = Arc::new(Table {
            schema,
            frames: (ipc, tail),
        });
        self.tables
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(key, table.clone());
        Ok(table)
    }
}

/// `batch`, a manifest's table, as the footer holds it: the Arrow IPC
/// stream of the batch (the bytes `StreamWriter` writes, between the frames
/// `frames` of its schema), LZ4-compressed as one block.
fn dataframe_part(batch: &RecordBatch, frames: &Frames) -> Result<DataframePart, String> {
    let options = IpcWriteOptions::default();
    let (dictionaries, message) = IpcDataGenerator::default()
        .encode(
            batch,
            &mut DictionaryTracker::new(false),
            &options,
            &mut Default::default(),
        )
        .map_err(|e| e.to_string())?;
    // A manifest's columns are ids, flags, counts, offsets and times: no
    // dictionary, whose batches would have to come first.
    if !dictionaries.is_empty() {
        return Err("a manifest table with a dictionary column".into());
    }
    let mut ipc = Vec::with_capacity(
        frames.0.len() + message.ipc_message.len() + message.arrow_data.len() + 64,
    );
    ipc.extend_from_slice(&frames.0);
    write_message(&mut ipc, message, &options).map_err(|e| e.to_string())?;
    ipc.extend_from_slice(&frames.1);
    let payload = lz4::block::compress(&ipc, None, false).map_err(|e| e.to_string())?;
    Ok(DataframePart {
        encoder_version: EncoderVersion::V0 as i32,
        payload: Some(payload.into()),
        compression: Compression::Lz4 as i32,
        uncompressed_size: ipc.len() as u64,
    })
}

/// Writes the footer of the stream whose messages end at file offset `end`:
/// the end-of-stream message holding the manifests of `manifests`, and the
/// stream footer that locates it, as the SDK's encoder writes them.
pub(crate) fn write(
    w: &mut impl std::io::Write,
    end: u64,
    manifests: Vec<(StoreId, Manifest<'_>)>,
    shared: &Shared,
) -> Result<(), String> {
    use re_protos::external::prost::Message as _;
    let footer = RrdFooter {
        manifests: manifests
            .into_iter()
            .map(|(store, m)| m.into_transport(&store, shared))
            .collect::<Result<_, _>>()?,
    };
    let mut out = Vec::with_capacity(footer.encoded_len() + 256);
    MessageHeader {
        kind: MessageKind::End,
        len: footer.encoded_len() as u64,
    }
    .to_rrd_bytes(&mut out)
    .map_err(|e| e.to_string())?;
    let at = end + out.len() as u64;
    let start = out.len();
    footer.to_rrd_bytes(&mut out).map_err(|e| e.to_string())?;
    let stream_footer = StreamFooter::from_rrd_footer_bytes(at, &out[start..]);
    stream_footer
        .to_rrd_bytes(&mut out)
        .map_err(|e| e.to_string())?;
    w.write_all(&out).map_err(|e| e.to_string())
}
