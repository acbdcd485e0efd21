"""Check a formation log's chunk indexes with the Python `mcap` reader (not ours).

usage: chunk_index.py LOG.mcap MIN_CHUNKS

Every chunk index in the summary points at a chunk record of the stated length, the
indexes are as many as the statistics' chunk count (at least MIN_CHUNKS) and in file
order, and reading every message through them gives the statistics' message count.
Prints "ok: <chunks> chunks, <messages> messages" on success.
"""

import struct
import sys

from mcap.reader import make_reader

CHUNK_OPCODE = 0x06


def main() -> None:
    path, min_chunks = sys.argv[1], int(sys.argv[2])
    with open(path, "rb") as f:
        data = f.read()
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary"
        indexes = summary.chunk_indexes
        stats = summary.statistics
        assert len(indexes) == stats.chunk_count, (len(indexes), stats.chunk_count)
        assert len(indexes) >= min_chunks, (len(indexes), min_chunks)
        previous_end = 0
        for i, index in enumerate(indexes):
            start = index.chunk_start_offset
            assert start >= previous_end, f"chunk index {i} out of order"
            opcode = data[start]
            (length,) = struct.unpack_from("<Q", data, start + 1)
            assert opcode == CHUNK_OPCODE, f"chunk index {i} points at opcode {opcode:#x}"
            assert 9 + length == index.chunk_length, (i, 9 + length, index.chunk_length)
            previous_end = start + index.chunk_length
        messages = sum(1 for _ in reader.iter_messages())
        assert messages == stats.message_count, (messages, stats.message_count)
    print(f"ok: {len(indexes)} chunks, {messages} messages")


if __name__ == "__main__":
    main()
