//! Walking an MCAP file's records while trusting nothing in it.
//!
//! Every length is checked against the bytes that are really there before it is used;
//! the footer's summary offsets and every index offset must point at a record of the
//! kind they name; each chunk's stated uncompressed size is checked against a per-chunk
//! limit and their sum against a global one before anything is decompressed; a chunk whose
//! CRC fails is dropped whole and its messages counted. Records are parsed by the `mcap`
//! crate ([`mcap::parse_record`], and its sans-I/O reader for the inside of a chunk); only
//! the 9-byte record framing is read here, so that a short file can be told apart from a
//! long record.
//!
//! What is read goes to a [`Visitor`]; what is wrong or lost comes back in the [`Walk`],
//! one plain sentence per problem.

use mcap::records::{self, Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// A chunk may state at most this many bytes uncompressed (the formation logger ends its
/// chunks at the first tick boundary after 16 MiB; the MCAP tools default to 4 MiB).
pub const MAX_CHUNK_UNCOMPRESSED: u64 = 64 << 20;

/// All chunks of one file together may state at most this many bytes uncompressed, plus
/// [`MAX_EXPANSION`] times the file's size: the bound on the work of reading one file.
/// (A formation log expands about 6.1 times, `defensive` seed 1 at zstd level 1; a
/// 1.7 MB file of chunks that inflate to 16 GiB stops after about 1 GiB.)
pub const MAX_TOTAL_UNCOMPRESSED: u64 = 1 << 30;

/// See [`MAX_TOTAL_UNCOMPRESSED`].
pub const MAX_EXPANSION: u64 = 32;

/// Opcode and length of a record header.
const FRAME: usize = 9;

/// What a walk hands on, in file order. Messages of a chunk are handed on only once the
/// whole chunk has been read and its CRC checked.
pub trait Visitor {
    /// The header record.
    fn header(&mut self, _header: &records::Header) {}
    /// A schema record (data section or summary; repeats included).
    fn schema(&mut self, _header: &records::SchemaHeader, _data: &[u8]) {}
    /// A channel record (data section or summary; repeats included).
    fn channel(&mut self, _channel: &records::Channel) {}
    /// A message.
    fn message(&mut self, _header: &records::MessageHeader, _data: &[u8]) {}
    /// A metadata record.
    fn metadata(&mut self, _metadata: &records::Metadata) {}
    /// An attachment (its CRC checked by the `mcap` crate when it has one).
    fn attachment(&mut self, _header: &records::AttachmentHeader, _data: &[u8]) {}
}

/// What a walk found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Walk {
    /// Every problem met, one sentence each (empty for a sound file).
    pub problems: Vec<String>,
    /// Messages handed to the visitor.
    pub messages: u64,
    /// Chunks read whole.
    pub chunks: u64,
    /// Chunks dropped (CRC failed, damaged, over a limit).
    pub chunks_dropped: u64,
    /// Messages known to be in the dropped chunks (at least this many were lost).
    pub messages_dropped: u64,
    /// The footer and end magic were found: the writer finished the file.
    pub finished: bool,
    /// The message count the statistics record states, if there is one.
    pub stated_messages: Option<u64>,
}

/// Walk `bytes` as an MCAP file.
pub fn walk(bytes: &[u8], visitor: &mut impl Visitor) -> Walk {
    let mut walker = Walker {
        bytes,
        walk: Walk::default(),
        decompressed: 0,
        data_end: None,
    };
    if bytes.len() < mcap::MAGIC.len() || &bytes[..mcap::MAGIC.len()] != mcap::MAGIC {
        walker
            .walk
            .problems
            .push("not an MCAP file (bad magic at the start)".to_owned());
        return walker.walk;
    }
    walker.summary_channels(visitor);
    walker.records(visitor);
    walker.check_counts();
    walker.walk
}

/// The kind of record an opcode names, for messages.
fn kind(opcode: u8) -> String {
    match opcode {
        op::HEADER => "header".into(),
        op::FOOTER => "footer".into(),
        op::SCHEMA => "schema".into(),
        op::CHANNEL => "channel".into(),
        op::MESSAGE => "message".into(),
        op::CHUNK => "chunk".into(),
        op::MESSAGE_INDEX => "message index".into(),
        op::CHUNK_INDEX => "chunk index".into(),
        op::ATTACHMENT => "attachment".into(),
        op::ATTACHMENT_INDEX => "attachment index".into(),
        op::STATISTICS => "statistics".into(),
        op::METADATA => "metadata".into(),
        op::METADATA_INDEX => "metadata index".into(),
        op::SUMMARY_OFFSET => "summary offset".into(),
        op::DATA_END => "data end".into(),
        other => format!("record of opcode 0x{other:02x}"),
    }
}

/// The opcode and whole length (header included) of the record at `offset`, if its header
/// and its body both lie inside `bytes`.
fn frame_at(bytes: &[u8], offset: u64) -> Option<(u8, u64)> {
    let start = usize::try_from(offset).ok()?;
    let header = bytes.get(start..start.checked_add(FRAME)?)?;
    let len = u64::from_le_bytes(header[1..FRAME].try_into().ok()?);
    let whole = len.checked_add(FRAME as u64)?;
    (offset.checked_add(whole)? <= bytes.len() as u64).then_some((header[0], whole))
}

struct Walker<'a> {
    bytes: &'a [u8],
    walk: Walk,
    /// Sum of the uncompressed sizes the chunks read so far state.
    decompressed: u64,
    /// Offset of the data end record, once met.
    data_end: Option<u64>,
}

enum Flow {
    Go,
    Stop,
}

impl Walker<'_> {
    fn problem(&mut self, text: String) {
        self.walk.problems.push(text);
    }

    /// Schemas and channels from the summary first, when the file's end looks finished,
    /// so that messages whose channel record sat in a lost chunk can still be named.
    /// Only a hint: the summary itself is checked when the walk reaches it.
    fn summary_channels(&mut self, visitor: &mut impl Visitor) {
        const FOOTER_RECORD: usize = FRAME + 20;
        let b = self.bytes;
        let magic = mcap::MAGIC.len();
        let Some(footer_pos) = b.len().checked_sub(magic + FOOTER_RECORD) else {
            return;
        };
        if footer_pos < magic || &b[b.len() - magic..] != mcap::MAGIC {
            return;
        }
        let Ok(Record::Footer(footer)) =
            mcap::parse_record(op::FOOTER, &b[footer_pos + FRAME..b.len() - magic])
        else {
            return;
        };
        if b[footer_pos] != op::FOOTER {
            return;
        }
        let mut at = footer.summary_start;
        if at < magic as u64 {
            return;
        }
        while at < footer_pos as u64 {
            let Some((opcode, len)) = frame_at(b, at) else {
                return;
            };
            if at + len > footer_pos as u64 {
                return;
            }
            if opcode == op::SCHEMA || opcode == op::CHANNEL {
                let body = &b[at as usize + FRAME..(at + len) as usize];
                if let Ok(record) = mcap::parse_record(opcode, body) {
                    self.deliver(&record, visitor);
                }
            }
            at += len;
        }
    }

    /// The top-level record loop: frame, then dispatch by kind.
    fn records(&mut self, visitor: &mut impl Visitor) {
        let bytes = self.bytes;
        let mut pos = mcap::MAGIC.len();
        loop {
            let rest = bytes.len() - pos;
            if rest == 0 {
                self.problem(format!(
                    "the file is truncated: it ends after offset {pos} without a footer (the writer did not finish; no summary)"
                ));
                return;
            }
            if rest < FRAME {
                self.problem(format!(
                    "the file is truncated: it ends inside a record ({rest} bytes at offset {pos}, a record header alone is {FRAME}); those {rest} bytes are lost"
                ));
                return;
            }
            let opcode = bytes[pos];
            let mut len = [0u8; 8];
            len.copy_from_slice(&bytes[pos + 1..pos + FRAME]);
            let len = u64::from_le_bytes(len);
            let available = (rest - FRAME) as u64;
            if len > available {
                self.problem(format!(
                    "the file is truncated: it ends inside a record (the {} at offset {pos} states {len} bytes, {available} are present); the {rest} bytes from offset {pos} on are lost",
                    kind(opcode)
                ));
                return;
            }
            // len ≤ available < usize::MAX here.
            let end = pos + FRAME + len as usize;
            if pos == mcap::MAGIC.len() && opcode != op::HEADER {
                self.problem(format!(
                    "the first record is a {}, not a header",
                    kind(opcode)
                ));
            }
            let flow = match opcode {
                op::FOOTER => {
                    self.footer(pos, &bytes[pos + FRAME..end], &bytes[end..]);
                    return;
                }
                op::CHUNK => self.chunk(pos, &bytes[pos..end], visitor),
                _ => {
                    self.record(pos, opcode, &bytes[pos + FRAME..end], visitor);
                    Flow::Go
                }
            };
            if let Flow::Stop = flow {
                return;
            }
            pos = end;
        }
    }

    /// A record outside chunks: parsed by the `mcap` crate, checked, handed on.
    fn record(&mut self, pos: usize, opcode: u8, body: &[u8], visitor: &mut impl Visitor) {
        let record = match mcap::parse_record(opcode, body) {
            Ok(r) => r,
            Err(e) => {
                self.problem(format!("bad {} record at offset {pos}: {e}", kind(opcode)));
                if opcode == op::MESSAGE {
                    self.walk.messages_dropped += 1;
                }
                return;
            }
        };
        match record {
            Record::DataEnd(end) => {
                self.data_end = Some(pos as u64);
                if end.data_section_crc != 0 {
                    let calculated = crc32fast::hash(&self.bytes[..pos]);
                    if calculated != end.data_section_crc {
                        self.problem(format!(
                            "the data section fails its CRC (stated {:08x}, computed {calculated:08x})",
                            end.data_section_crc
                        ));
                    }
                }
            }
            Record::ChunkIndex(index) => self.check_chunk_index(pos, &index),
            Record::AttachmentIndex(index) => self.check_points_at(
                pos,
                "attachment index",
                index.offset,
                Some(index.length),
                op::ATTACHMENT,
            ),
            Record::MetadataIndex(index) => self.check_points_at(
                pos,
                "metadata index",
                index.offset,
                Some(index.length),
                op::METADATA,
            ),
            Record::SummaryOffset(offset) => self.check_summary_offset(pos, &offset),
            Record::Statistics(stats) => self.walk.stated_messages = Some(stats.message_count),
            other => self.deliver(&other, visitor),
        }
    }

    /// Hand a content record to the visitor.
    fn deliver(&mut self, record: &Record<'_>, visitor: &mut impl Visitor) {
        match record {
            Record::Header(h) => visitor.header(h),
            Record::Schema { header, data } => visitor.schema(header, data),
            Record::Channel(c) => visitor.channel(c),
            Record::Message { header, data } => {
                self.walk.messages += 1;
                visitor.message(header, data);
            }
            Record::Metadata(m) => visitor.metadata(m),
            Record::Attachment { header, data, .. } => visitor.attachment(header, data),
            _ => {}
        }
    }

    /// A chunk: sizes checked against the limits, then read whole (CRC first) or dropped.
    fn chunk(&mut self, pos: usize, record: &[u8], visitor: &mut impl Visitor) -> Flow {
        let header = match mcap::parse_record(op::CHUNK, &record[FRAME..]) {
            Ok(Record::Chunk { header, .. }) => header,
            Ok(_) => return Flow::Go,
            Err(e) => {
                self.drop_chunk(pos, record, format!("is damaged ({e})"));
                return Flow::Go;
            }
        };
        if header.uncompressed_size > MAX_CHUNK_UNCOMPRESSED {
            self.walk.chunks_dropped += 1;
            self.problem(format!(
                "the chunk at offset {pos} states {} bytes uncompressed, over the limit of {MAX_CHUNK_UNCOMPRESSED}: it is skipped, with whatever messages it holds",
                header.uncompressed_size
            ));
            return Flow::Go;
        }
        self.decompressed += header.uncompressed_size;
        let limit = MAX_TOTAL_UNCOMPRESSED
            .saturating_add(MAX_EXPANSION.saturating_mul(self.bytes.len() as u64));
        if self.decompressed > limit {
            self.problem(format!(
                "the chunks up to offset {pos} state {} bytes uncompressed in all, over the limit of {limit} for a file of this size: reading stops there; the {} bytes from offset {pos} on are not read",
                self.decompressed,
                self.bytes.len() - pos
            ));
            return Flow::Stop;
        }
        let mut content = Vec::new();
        let read = read_chunk(record, true, |opcode, data| {
            content.push(mcap::parse_record(opcode, data)?.into_owned());
            Ok(())
        });
        match read {
            Ok(()) => {
                self.walk.chunks += 1;
                for r in &content {
                    self.deliver(r, visitor);
                }
            }
            Err(mcap::McapError::BadChunkCrc { saved, calculated }) => self.drop_chunk(
                pos,
                record,
                format!("fails its CRC (stated {saved:08x}, computed {calculated:08x})"),
            ),
            Err(e) => self.drop_chunk(pos, record, format!("is damaged ({e})")),
        }
        Flow::Go
    }

    /// Drop a chunk, counting the messages that can still be seen in it.
    fn drop_chunk(&mut self, pos: usize, record: &[u8], why: String) {
        let mut seen = 0u64;
        let all = read_chunk(record, false, |opcode, _| {
            seen += u64::from(opcode == op::MESSAGE);
            Ok(())
        })
        .is_ok();
        self.walk.chunks_dropped += 1;
        self.walk.messages_dropped += seen;
        let lost = if all {
            format!("its {seen} messages are dropped")
        } else {
            format!("its messages are dropped ({seen} or more)")
        };
        self.problem(format!("the chunk at offset {pos} {why}: {lost}"));
    }

    /// Footer, end magic, and the summary the footer points to.
    fn footer(&mut self, pos: usize, body: &[u8], tail: &[u8]) {
        let footer = match mcap::parse_record(op::FOOTER, body) {
            Ok(Record::Footer(f)) => f,
            Ok(_) => return,
            Err(e) => {
                self.problem(format!("bad footer at offset {pos}: {e}"));
                return;
            }
        };
        if tail == mcap::MAGIC {
            self.walk.finished = true;
        } else if tail.is_empty() {
            self.problem("the file is truncated: no end magic after the footer".to_owned());
        } else if tail.len() < mcap::MAGIC.len() || &tail[..mcap::MAGIC.len()] != mcap::MAGIC {
            self.problem("bad end magic after the footer".to_owned());
        } else {
            self.problem(format!(
                "{} bytes after the end magic",
                tail.len() - mcap::MAGIC.len()
            ));
        }
        self.check_summary(pos as u64, &footer);
    }

    /// The footer's summary offsets must lead, record by record, to the footer; its CRC
    /// must match.
    fn check_summary(&mut self, footer_pos: u64, footer: &records::Footer) {
        let start = footer.summary_start;
        if start != 0 {
            if let Some(data_end) = self.data_end {
                if start <= data_end {
                    self.problem(format!(
                        "the footer's summary start {start} lies in the data section (data end at {data_end})"
                    ));
                    return;
                }
            }
            if !self.chain_reaches(start, footer_pos) {
                self.problem(format!(
                    "the footer's summary start {start} does not lead record by record to the footer at {footer_pos}"
                ));
                return;
            }
        }
        let offsets = footer.summary_offset_start;
        if offsets != 0 {
            let in_summary = start != 0 && offsets >= start && offsets < footer_pos;
            if !in_summary || frame_at(self.bytes, offsets).map(|f| f.0) != Some(op::SUMMARY_OFFSET)
            {
                self.problem(format!(
                    "the footer's summary offset start {offsets} does not point at a summary offset record"
                ));
            }
        }
        if footer.summary_crc != 0 {
            let from = if start != 0 { start } else { footer_pos } as usize;
            // Everything up to and including summary_offset_start, inside the footer.
            let to = footer_pos as usize + FRAME + 16;
            if let Some(covered) = self.bytes.get(from..to) {
                let calculated = crc32fast::hash(covered);
                if calculated != footer.summary_crc {
                    self.problem(format!(
                        "the summary fails its CRC (stated {:08x}, computed {calculated:08x})",
                        footer.summary_crc
                    ));
                }
            }
        }
    }

    /// Whether framing records from `from` arrives exactly at `to`.
    fn chain_reaches(&self, from: u64, to: u64) -> bool {
        let mut at = from;
        while at < to {
            match frame_at(self.bytes, at) {
                Some((_, len)) => at += len,
                None => return false,
            }
        }
        at == to
    }

    /// An index in the summary must point at a whole record of the kind it names, inside
    /// the data section.
    fn check_points_at(
        &mut self,
        pos: usize,
        what: &str,
        offset: u64,
        length: Option<u64>,
        opcode: u8,
    ) {
        let limit = self.data_end.unwrap_or(pos as u64);
        let ok = match frame_at(self.bytes, offset) {
            Some((found, len)) => {
                found == opcode
                    && length.is_none_or(|l| l == len)
                    && offset >= mcap::MAGIC.len() as u64
                    && offset.saturating_add(len) <= limit
            }
            None => false,
        };
        if !ok {
            self.problem(format!(
                "the {what} at offset {pos} points to offset {offset}, where there is no {} of that length",
                kind(opcode)
            ));
        }
    }

    fn check_chunk_index(&mut self, pos: usize, index: &records::ChunkIndex) {
        let before = self.walk.problems.len();
        self.check_points_at(
            pos,
            "chunk index",
            index.chunk_start_offset,
            Some(index.chunk_length),
            op::CHUNK,
        );
        if self.walk.problems.len() > before {
            return;
        }
        let chunk_end = index.chunk_start_offset.saturating_add(index.chunk_length);
        for &offset in index.message_index_offsets.values() {
            if offset < chunk_end {
                self.problem(format!(
                    "the chunk index at offset {pos} points to a message index at {offset}, inside or before its chunk"
                ));
                return;
            }
            let before = self.walk.problems.len();
            self.check_points_at(pos, "chunk index", offset, None, op::MESSAGE_INDEX);
            if self.walk.problems.len() > before {
                return;
            }
        }
    }

    fn check_summary_offset(&mut self, pos: usize, offset: &records::SummaryOffset) {
        let first = self.data_end.map_or(0, |d| d);
        let end = offset.group_start.saturating_add(offset.group_length);
        let opcode = frame_at(self.bytes, offset.group_start).map(|f| f.0);
        if offset.group_start <= first || end > pos as u64 || opcode != Some(offset.group_opcode) {
            self.problem(format!(
                "the summary offset at {pos} points to a group of {} records at {} that is not there",
                kind(offset.group_opcode),
                offset.group_start
            ));
        }
    }

    /// The statistics record's message count against what was read.
    fn check_counts(&mut self) {
        let Some(stated) = self.walk.stated_messages else {
            return;
        };
        let read = self.walk.messages;
        if stated > read {
            self.problem(format!(
                "the statistics record states {stated} messages; {read} were read: {} are lost",
                stated - read
            ));
        } else if stated < read {
            self.problem(format!(
                "the statistics record states {stated} messages, but {read} were read"
            ));
        }
    }
}

/// Read the records inside one chunk record (`record` = opcode, length, body) with the
/// `mcap` crate's sans-I/O reader. With `validate`, a chunk with a CRC is decompressed
/// whole and checked before any record is handed on; decompression never goes beyond the
/// chunk's stated size, which the caller has bounded.
fn read_chunk(
    record: &[u8],
    validate: bool,
    mut on_record: impl FnMut(u8, &[u8]) -> mcap::McapResult<()>,
) -> mcap::McapResult<()> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(validate)
            .with_prevalidate_chunk_crcs(validate)
            .with_record_length_limit(MAX_CHUNK_UNCOMPRESSED as usize),
    );
    let mut input = record;
    while let Some(event) = reader.next_event() {
        match event? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(input.len());
                reader.insert(n).copy_from_slice(&input[..n]);
                reader.notify_read(n);
                input = &input[n..];
            }
            LinearReadEvent::Record { opcode, data } => on_record(opcode, data)?,
        }
    }
    Ok(())
}
