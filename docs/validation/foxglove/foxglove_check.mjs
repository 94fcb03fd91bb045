// Reads a spin_att output bag the way Foxglove Studio does and decodes every message.
//
//   npm ci --prefix docs/validation/foxglove      (the exact packages of package-lock.json)
//   node docs/validation/foxglove/foxglove_check.mjs out/demo/bag
//
// @mcap/core 2.2.2 reads the .mcap file twice: once as a stream with CRC checks on (every chunk,
// the data section), once through its summary (McapIndexedReader, as Foxglove opens a file), with
// per-chunk CRC checks. Each schema is parsed by @foxglove/rosmsg (ROS 2 .msg text) and every
// message decoded by @foxglove/rosmsg2-serialization's MessageReader, chunks inflated by
// @foxglove/wasm-zstd (Foxglove's zstd). Then, on the decoded objects: every header.stamp and
// log time on the flight's UTC date, no stamp twice in one stream, /tf unit quaternions equal to
// /attitude/quaternion, /tf_static frames, topic_type_hash on every channel, the rosbag2 record.
// Exit status 0 when every check holds, 1 otherwise.
import { readFileSync, readdirSync, openSync, readSync, fstatSync } from "node:fs";
import { join } from "node:path";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import zstd from "@foxglove/wasm-zstd";

const bagDir = process.argv[2];
const flightDay = process.argv[3] ?? "2022-01-01";
if (!bagDir) {
  console.error("usage: node foxglove_check.mjs BAG_DIR [YYYY-MM-DD]");
  process.exit(2);
}
const file = join(bagDir, readdirSync(bagDir).find((f) => f.endsWith(".mcap")));
await zstd.isLoaded;
const decompressHandlers = { zstd: (data, size) => zstd.decompress(data, Number(size)) };
const failures = [];
const check = (ok, what) => { if (!ok) failures.push(what); };

// 1. stream pass, CRCs on
const bytes = readFileSync(file);
const stream = new McapStreamReader({ validateCrcs: true, decompressHandlers });
stream.append(bytes);
const streamCounts = {};
let rec;
while ((rec = stream.nextRecord()) !== undefined) streamCounts[rec.type] = (streamCounts[rec.type] ?? 0) + 1;
check(stream.done(), "stream reader did not reach the footer");

// 2. indexed pass (Foxglove's way of opening a file), CRCs on, every message decoded
const fd = openSync(file, "r");
const readable = {
  size: async () => BigInt(fstatSync(fd).size),
  read: async (offset, size) => {
    const buf = Buffer.alloc(Number(size));
    readSync(fd, buf, 0, Number(size), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const readers = new Map();
for (const [id, schema] of reader.schemasById) {
  check(schema.encoding === "ros2msg", `schema ${schema.name}: encoding ${schema.encoding}`);
  readers.set(id, new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true })));
}
const perTopic = {};
const trailing = {};
const seen = new Map();
const tf = new Map();
const att = new Map();
const staticFrames = new Set();
let stamps = 0;
const ns = (t) => BigInt(t.sec) * 1000000000n + BigInt(t.nanosec);
const day = (t) => new Date(Number(t / 1000000n)).toISOString().slice(0, 10);
const key = (schema, m) => ({
  "spin_att_msgs/msg/SatTrack": `${m.antenna_id}/${m.prn}`,
  "spin_att_msgs/msg/DiffPhase": `${m.prn}`,
  "spin_att_msgs/msg/GpsEphemeris": `${m.prn}`,
})[schema] ?? "";
for await (const msg of reader.readMessages({ validateCrcs: true })) {
  const channel = reader.channelsById.get(msg.channelId);
  const schema = reader.schemasById.get(channel.schemaId).name;
  const mr = readers.get(channel.schemaId);
  const m = mr.readMessage(msg.data);
  if (mr.lastReadHadTrailingBytes()) {
    const extra = msg.data.byteLength - mr.lastReadByteLength();
    trailing[channel.topic] = Math.max(trailing[channel.topic] ?? 0, extra);
  }
  perTopic[channel.topic] = (perTopic[channel.topic] ?? 0) + 1;
  check(day(msg.logTime) === flightDay, `${channel.topic}: log time ${msg.logTime} not on ${flightDay}`);
  const headers = m.header ? [[key(schema, m), m.header]] : (m.transforms ?? []).map((t) => [t.child_frame_id, t.header]);
  for (const [k, h] of headers) {
    const t = ns(h.stamp);
    stamps += 1;
    check(day(t) === flightDay, `${channel.topic}: stamp ${t} not on ${flightDay}`);
    const id = `${channel.topic}|${k}|${t}`;
    check(!seen.has(id), `${channel.topic}: stamp ${t} twice in stream '${k}'`);
    seen.set(id, true);
  }
  if (channel.topic === "/tf") for (const t of m.transforms) tf.set(`${t.child_frame_id}|${ns(t.header.stamp)}`, t.transform.rotation);
  if (channel.topic === "/tf_static") for (const t of m.transforms) staticFrames.add(`${t.header.frame_id}->${t.child_frame_id}`);
  if (channel.topic === "/attitude/quaternion") att.set(`body|${ns(m.header.stamp)}`, m.quaternion);
}
let tfMax = 0;
let normMax = 0;
for (const [k, q] of att) {
  const r = tf.get(k);
  check(r !== undefined, `/tf lacks ${k}`);
  if (!r) continue;
  tfMax = Math.max(tfMax, Math.abs(r.x - q.x), Math.abs(r.y - q.y), Math.abs(r.z - q.z), Math.abs(r.w - q.w));
}
for (const q of tf.values()) normMax = Math.max(normMax, Math.abs(Math.hypot(q.x, q.y, q.z, q.w) - 1));
check(tfMax <= 1e-9 && normMax <= 1e-9, `/tf vs /attitude/quaternion ${tfMax}, |q| - 1 ${normMax}`);
for (const f of ["body->antenna_A", "body->antenna_B", "body->hci"]) check(staticFrames.has(f), `/tf_static lacks ${f}`);
const hashes = [...reader.channelsById.values()].filter((c) => /^RIHS01_[0-9a-f]{64}$/.test(c.metadata.get("topic_type_hash") ?? ""));
check(hashes.length === reader.channelsById.size, "a channel has no RIHS01 topic_type_hash");
let customKeys = [];
for await (const md of reader.readMetadata({ name: "rosbag2" })) {
  const text = md.metadata.get("serialized_metadata") ?? "";
  customKeys = [...text.matchAll(/^ {2}(spin_att\.[a-z_]+):/gm)].map((x) => x[1]);
}
check(customKeys.includes("spin_att.time_base") && customKeys.includes("spin_att.run_info"), "rosbag2 record lacks custom_data");
const total = Object.values(perTopic).reduce((a, b) => a + b, 0);
check(total === Number(reader.statistics.messageCount) && total === streamCounts.Message, "message counts differ");

console.log(`file: ${file} (${bytes.length} bytes), profile ${reader.header.profile}, library ${reader.header.library}`);
console.log(`stream pass (CRCs checked): ${JSON.stringify(streamCounts)}`);
console.log(`indexed pass: ${reader.chunkIndexes.length} chunks, ${reader.schemasById.size} schemas, ${reader.channelsById.size} channels (topic_type_hash on ${hashes.length})`);
console.log(`decoded ${total} messages, every one; ${stamps} header stamps, all on ${flightDay} UTC, none twice in a stream`);
for (const t of Object.keys(perTopic).sort()) console.log(`  ${t}: ${perTopic[t]}${trailing[t] ? ` (trailing CDR padding up to ${trailing[t]} bytes)` : ""}`);
console.log(`/tf: ${tf.size} transforms; max |q_tf - q_attitude| = ${tfMax}, max ||q| - 1| = ${normMax.toExponential(2)}`);
console.log(`/tf_static: ${[...staticFrames].sort().join(", ")}`);
console.log(`rosbag2 metadata record custom_data: ${customKeys.join(", ")}`);
console.log(failures.length ? `FAILED:\n  ${failures.slice(0, 20).join("\n  ")}` : "all checks passed");
process.exit(failures.length ? 1 : 0);
