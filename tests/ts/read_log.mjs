// Reads a wbik MCAP log with the official TypeScript reader (@mcap/core, indexed: summary, chunk
// indexes, message indexes) and decodes every message with protobufjs from the FileDescriptorSet
// embedded as its channel's schema; a ROS 2 channel (schema encoding ros2msg, messages in cdr, as
// /robot_description) with @foxglove/rosmsg and @foxglove/rosmsg2-serialization, as Foxglove reads
// it. Prints one JSON object for the Python test to compare.
//
//   node read_log.mjs LOG.mcap
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import protobuf from "protobufjs";
import "protobufjs/ext/descriptor.js";
import { parse as parseRosMsg } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const path = process.argv[2];
const fh = await open(path, "r");
const size = (await fh.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await fh.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
});

const types = new Map(); // schema id -> { decode(bytes) -> object, name }
for (const [id, schema] of reader.schemasById) {
  if (schema.encoding === "protobuf") {
    const type = protobuf.Root.fromDescriptor(schema.data).lookupType(schema.name);
    types.set(id, { name: type.fullName.replace(/^\./, ""), decode: (b) => type.toObject(type.decode(b), opts) });
  } else if (schema.encoding === "ros2msg") {
    const ros = new MessageReader(parseRosMsg(new TextDecoder().decode(schema.data), { ros2: true }));
    types.set(id, { name: schema.name, decode: (b) => ros.readMessage(b) });
  } else throw new Error(`schema ${schema.name}: encoding ${schema.encoding}`);
}

const out = {
  library: reader.header.library,
  statistics: { messageCount: String(reader.statistics?.messageCount ?? "") },
  channels: {},
  metadata: {},
  decoded: 0,
  requests: [],
  replies: [],
  errors: [],
  tf: [],
  robotDescriptionLength: -1,
  robotDescription: null,
};
const opts = { longs: String, enums: String, defaults: false };
for (const [, ch] of reader.channelsById) {
  out.channels[ch.topic] = { schema: reader.schemasById.get(ch.schemaId).name, encoding: ch.messageEncoding, count: 0 };
}
for await (const meta of reader.readMetadata()) out.metadata[meta.name] = Object.fromEntries(meta.metadata);

// Field names as protobufjs reflects them from a descriptor (snake_case kept or camelCased).
const get = (obj, snake) => obj?.[snake] ?? obj?.[snake.replace(/_([a-z])/g, (_, c) => c.toUpperCase())];
for await (const msg of reader.readMessages()) {
  const ch = reader.channelsById.get(msg.channelId);
  const type = types.get(ch.schemaId);
  const obj = type.decode(msg.data);
  out.decoded += 1;
  out.channels[ch.topic].count += 1;
  const name = type.name;
  if (name === "wbik.v1.SolveRequest") out.requests.push({ id: get(obj, "request_id"), logTime: String(msg.logTime), publishTime: String(msg.publishTime), feet: (obj.feet ?? []).map((f) => f.frame) });
  else if (name === "wbik.v1.SolveReply") out.replies.push({ id: get(obj, "request_id"), status: obj.status, jointPositions: get(obj, "joint_positions") ?? [], iterations: obj.iterations ?? 0 });
  else if (name === "wbik.v1.ErrorReply") out.errors.push({ id: get(obj, "request_id") ?? "", code: obj.code, field: obj.field ?? "" });
  else if (name === "foxglove.FrameTransforms") out.tf.push((obj.transforms ?? []).map((t) => [get(t, "parent_frame_id"), get(t, "child_frame_id"), t.translation?.x ?? 0, t.translation?.y ?? 0, t.translation?.z ?? 0]));
  if (ch.topic === "/robot_description") {
    out.robotDescriptionLength = (obj.data ?? "").length;
    out.robotDescription = { schema: name, encoding: ch.messageEncoding, data: obj.data };
  }
}
await fh.close();
process.stdout.write(JSON.stringify(out) + "\n");
