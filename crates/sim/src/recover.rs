//! Rewriting what can be read of a damaged MCAP file (typically a log whose writer was
//! killed) into a finished file: every chunk that is complete and passes its CRC, every
//! record outside chunks, a fresh summary. Like the MCAP tools' `recover`.
//!
//! Reading is [`mcap_walk`]'s (it trusts nothing); writing is the `mcap` crate's
//! [`mcap::Writer`], which re-chunks the messages and writes the indexes and summary.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records;

use crate::mcap_walk::{self, Visitor, Walk};

/// What a recovery kept and lost.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovery {
    /// What the walk of the input found (problems, chunks read and dropped).
    pub walk: Walk,
    /// Messages written to the output.
    pub messages_written: u64,
    /// Messages skipped because their channel was defined in a part that was lost.
    pub messages_orphaned: u64,
}

/// Why a recovery failed.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The input is not an MCAP file at all.
    #[error("{0}")]
    NotMcap(String),
    /// The output could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// Output file.
        path: String,
        /// Cause.
        source: mcap::McapError,
    },
}

struct Rewriter<W: std::io::Write + std::io::Seek> {
    writer: mcap::Writer<W>,
    /// Input schema id → output schema id.
    schemas: HashMap<u16, u16>,
    /// Input channel id → output channel id.
    channels: HashMap<u16, u16>,
    written: u64,
    orphaned: u64,
    /// The first write error; later records are skipped.
    error: Option<mcap::McapError>,
}

impl<W: std::io::Write + std::io::Seek> Rewriter<W> {
    fn attempt<T>(
        &mut self,
        f: impl FnOnce(&mut mcap::Writer<W>) -> mcap::McapResult<T>,
    ) -> Option<T> {
        if self.error.is_some() {
            return None;
        }
        f(&mut self.writer).map_err(|e| self.error = Some(e)).ok()
    }
}

impl<W: std::io::Write + std::io::Seek> Visitor for Rewriter<W> {
    fn schema(&mut self, header: &records::SchemaHeader, data: &[u8]) {
        if self.schemas.contains_key(&header.id) {
            return;
        }
        if let Some(id) = self.attempt(|w| w.add_schema(&header.name, &header.encoding, data)) {
            self.schemas.insert(header.id, id);
        }
    }

    fn channel(&mut self, c: &records::Channel) {
        if self.channels.contains_key(&c.id) {
            return;
        }
        let schema = match c.schema_id {
            0 => Some(0),
            id => self.schemas.get(&id).copied(),
        };
        let Some(schema) = schema else {
            return;
        };
        if let Some(id) =
            self.attempt(|w| w.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata))
        {
            self.channels.insert(c.id, id);
        }
    }

    fn message(&mut self, header: &records::MessageHeader, data: &[u8]) {
        let Some(&channel_id) = self.channels.get(&header.channel_id) else {
            self.orphaned += 1;
            return;
        };
        let header = records::MessageHeader {
            channel_id,
            ..*header
        };
        if self
            .attempt(|w| w.write_to_known_channel(&header, data))
            .is_some()
        {
            self.written += 1;
        }
    }

    fn metadata(&mut self, m: &records::Metadata) {
        self.attempt(|w| w.write_metadata(m));
    }

    fn attachment(&mut self, header: &records::AttachmentHeader, data: &[u8]) {
        let attachment = mcap::Attachment {
            log_time: header.log_time,
            create_time: header.create_time,
            name: header.name.clone(),
            media_type: header.media_type.clone(),
            data: std::borrow::Cow::Borrowed(data),
        };
        self.attempt(|w| w.attach(&attachment));
    }
}

/// Read `input` (the bytes of an MCAP file, damaged or not) and write what is readable to
/// `out` as a finished MCAP file.
pub fn recover(input: &[u8], out: &Path) -> Result<Recovery, RecoverError> {
    if input.len() < mcap::MAGIC.len() || &input[..mcap::MAGIC.len()] != mcap::MAGIC {
        return Err(RecoverError::NotMcap(
            "not an MCAP file (bad magic at the start): nothing to recover".to_owned(),
        ));
    }
    let write_error = |source| RecoverError::Write {
        path: out.display().to_string(),
        source,
    };
    let file = File::create(out).map_err(|e| write_error(e.into()))?;
    let writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .chunk_size(Some(1 << 20))
        .create(BufWriter::new(file))
        .map_err(write_error)?;
    let mut rewriter = Rewriter {
        writer,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        written: 0,
        orphaned: 0,
        error: None,
    };
    let walk = mcap_walk::walk(input, &mut rewriter);
    if let Some(e) = rewriter.error.take() {
        return Err(write_error(e));
    }
    rewriter.writer.finish().map_err(write_error)?;
    std::io::Write::flush(&mut rewriter.writer.into_inner()).map_err(|e| write_error(e.into()))?;
    Ok(Recovery {
        walk,
        messages_written: rewriter.written,
        messages_orphaned: rewriter.orphaned,
    })
}
