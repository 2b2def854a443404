// Reads one MCAP file with @mcap/core (the reader Foxglove uses) and prints what it saw as JSON.
//
// Usage: node read_bag.mjs FILE.mcap
// Both of its readers are used: the indexed one (summary, index, CRCs of chunks) and the
// streaming one (every record in file order, data and summary CRCs).
import { createHash } from 'node:crypto';
import { open, readFile } from 'node:fs/promises';

import { McapIndexedReader, McapStreamReader } from '@mcap/core';

const path = process.argv[2];
const handle = await open(path, 'r');
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, length) => {
    const buffer = new Uint8Array(Number(length));
    await handle.read(buffer, 0, buffer.length, Number(offset));
    return buffer;
  },
};

const decoder = new TextDecoder();
const indexed = await McapIndexedReader.Initialize({ readable });
const schemas = [...indexed.schemasById.values()].map((s) => ({
  id: s.id, name: s.name, encoding: s.encoding, data: decoder.decode(s.data),
}));
const channels = [...indexed.channelsById.values()].map((c) => ({
  id: c.id, topic: c.topic, messageEncoding: c.messageEncoding, schemaId: c.schemaId,
  metadata: Object.fromEntries(c.metadata),
}));

// Per topic: count, first and last log time, and a digest of every payload in order.
const topics = {};
for await (const message of indexed.readMessages({ validateCrcs: true })) {
  const topic = indexed.channelsById.get(message.channelId).topic;
  const entry = topics[topic] ??= { count: 0, first: null, last: null, hash: createHash('sha256') };
  entry.count += 1;
  entry.first ??= message.logTime.toString();
  entry.last = message.logTime.toString();
  if (message.publishTime !== message.logTime || message.sequence !== 0) {
    throw new Error(`${topic}: publish time or sequence differs from rosbag2's`);
  }
  entry.hash.update(message.data);
}
const messages = Object.fromEntries(Object.entries(topics).map(([topic, e]) => [
  topic, { count: e.count, first: e.first, last: e.last, sha256: e.hash.digest('hex') }]));

const metadata = [];
for await (const record of indexed.readMetadata()) {
  metadata.push({ name: record.name, metadata: Object.fromEntries(record.metadata) });
}

const stream = new McapStreamReader({ validateCrcs: true });
stream.append(await readFile(path));
const opcodes = {};
for (let record; (record = stream.nextRecord()); ) {
  opcodes[record.type] = (opcodes[record.type] ?? 0) + 1;
}
if (!stream.done()) {
  throw new Error(`the stream reader stopped with ${stream.bytesRemaining()} bytes left`);
}
await handle.close();

const stats = indexed.statistics;
console.log(JSON.stringify({
  header: { profile: indexed.header.profile, library: indexed.header.library },
  schemas,
  channels,
  statistics: {
    messageCount: stats.messageCount.toString(),
    schemaCount: stats.schemaCount,
    channelCount: stats.channelCount,
    chunkCount: stats.chunkCount,
    metadataCount: stats.metadataCount,
    channelMessageCounts: Object.fromEntries(
      [...stats.channelMessageCounts].map(([id, n]) => [id, n.toString()])),
  },
  chunkIndexes: indexed.chunkIndexes.length,
  messages,
  metadata,
  streamRecords: opcodes,
}));
