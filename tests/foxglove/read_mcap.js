// Read an MCAP with Foxglove's own stack (@mcap/core + protobufjs, as its app does); print JSON.
const fs = require("fs/promises");
const { McapIndexedReader } = require("@mcap/core");
const { loadDecompressHandlers, protobufFromBinaryDescriptor } = require("@mcap/support");

async function main(path) {
  const fh = await fs.open(path, "r");
  const readable = {
    size: async () => BigInt((await fh.stat()).size),
    read: async (offset, size) => {
      const buf = Buffer.alloc(Number(size));
      await fh.read(buf, 0, Number(size), Number(offset));
      return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
    },
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: await loadDecompressHandlers() });
  const types = new Map();
  for (const [id, ch] of reader.channelsById) {
    const schema = reader.schemasById.get(ch.schemaId);
    const root = protobufFromBinaryDescriptor(schema.data);
    types.set(id, { topic: ch.topic, type: root.lookupType(schema.name) });
  }
  const counts = {}, last = {};
  let prev = -1n, ordered = true;
  for await (const msg of reader.readMessages()) {
    const { topic, type } = types.get(msg.channelId);
    const obj = type.toObject(type.decode(msg.data), { longs: String });
    counts[topic] = (counts[topic] || 0) + 1;
    last[topic] = obj;
    if (msg.logTime < prev) ordered = false;
    prev = msg.logTime;
  }
  console.log(JSON.stringify({ counts, ordered, joint_state: last["/arm/joint_state"], tf: last["/tf"],
    metadata: [...(await (async () => { const out = []; for await (const m of reader.readMetadata()) out.push(m.name); return out; })())],
    attachments: reader.attachmentIndexes.map((a) => a.name) }));
  await fh.close();
}
main(process.argv[2]).catch((e) => { console.error(e); process.exit(1); });
