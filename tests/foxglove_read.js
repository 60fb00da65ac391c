// Reads MCAP logs the way the Foxglove app does, with the libraries it is built on:
// @mcap/core (indexed and streaming readers, @mcap/support's decompression) and the official
// JSON schemas of @foxglove/schemas, validated with ajv. Used by tests/test_foxglove_official.py.
//
//   node foxglove_read.js LOG...      (NODE_PATH: a node_modules with those packages)
//
// Prints one JSON object per log: message counts read indexed and streaming, and problems:
// a channel whose encoding Foxglove does not decode, a JSON schema its parser refuses (one
// type name per field, ...), a foxglove.* schema that is not the official one, a message that
// is not JSON or not valid against the official schema.
"use strict";
const fs = require("fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { loadDecompressHandlers } = require("@mcap/support");
const official = require("@foxglove/schemas/jsonschema");
const Ajv = require("ajv");

const ENCODINGS = { json: ["jsonschema", ""], protobuf: ["protobuf"], flatbuffer: ["flatbuffer"],
  ros1: ["ros1msg"], cdr: ["ros2msg", "ros2idl", "omgidl"] };
const SCALARS = ["boolean", "string", "number", "integer"];

// Foxglove's JSON-schema parser: the shapes it turns into datatypes, and what it refuses.
function parserProblems(node, path, out) {
  if (!node || node.type !== "object") { out.push(`${path || "schema"}: not an object`); return; }
  if (!node.properties || typeof node.properties !== "object") {
    out.push(`${path || "schema"}: an object without properties`); return;
  }
  for (const [field, sub] of Object.entries(node.properties)) {
    const where = path ? `${path}.${field}` : field;
    if (Array.isArray(sub.oneOf)) {
      if (!sub.oneOf.every((a) => typeof a.const === "number")) out.push(`${where}: unsupported oneOf`);
      else if (!sub.oneOf.every((a) => typeof a.title === "string" && a.title)) out.push(`${where}: enum without titles`);
    } else if (sub.type === "string") {
      if (sub.contentEncoding !== undefined && sub.contentEncoding !== "base64") out.push(`${where}: contentEncoding`);
    } else if (["boolean", "number", "integer"].includes(sub.type)) {
      // a number
    } else if (sub.type === "object") {
      parserProblems(sub, where, out);
    } else if (sub.type === "array") {
      const t = sub.items && sub.items.type;
      if (t === "object") parserProblems(sub.items, where, out);
      else if (!SCALARS.includes(t)) out.push(`${where}: unsupported array item type ${JSON.stringify(t)}`);
    } else {
      out.push(`Unsupported type ${JSON.stringify(sub.type)} for ${where}`);
    }
  }
}

function deepEqual(a, b) { return JSON.stringify(sortKeys(a)) === JSON.stringify(sortKeys(b)); }
function sortKeys(v) {
  if (Array.isArray(v)) return v.map(sortKeys);
  if (v && typeof v === "object") return Object.fromEntries(Object.keys(v).sort().map((k) => [k, sortKeys(v[k])]));
  return v;
}

async function main() {
  const decompressHandlers = await loadDecompressHandlers();
  const ajv = new Ajv({ strict: false, allErrors: false });
  const validators = {};
  const text = new TextDecoder();
  for (const file of process.argv.slice(2)) {
    const problems = [];
    const bytes = fs.readFileSync(file);
    // indexed, as Foxglove opens a local file
    const readable = { size: async () => BigInt(bytes.length),
      read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)) };
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    const checked = new Set();
    let indexed = 0;
    for (const [id, channel] of reader.channelsById) {
      const schema = reader.schemasById.get(channel.schemaId);
      const schemaEncoding = schema ? schema.encoding : "";
      const allowed = ENCODINGS[channel.messageEncoding];
      if (!allowed || !allowed.includes(schemaEncoding)) {
        problems.push(`${channel.topic}: ${channel.messageEncoding}/${schemaEncoding} is not an encoding Foxglove decodes`);
        checked.add(id);
        continue;
      }
      if (channel.messageEncoding === "json" && schema) {
        const parsed = JSON.parse(text.decode(schema.data));
        const out = [];
        parserProblems(parsed, "", out);
        for (const p of out) problems.push(`${channel.topic}: schema ${schema.name}: ${p}`);
        if (schema.name.startsWith("foxglove.")) {
          const pub = official[schema.name.slice("foxglove.".length)];
          if (!pub) problems.push(`${channel.topic}: no official schema ${schema.name}`);
          else {
            if (!deepEqual(parsed, pub)) problems.push(`${channel.topic}: ${schema.name} is not the official schema`);
            validators[schema.name] = validators[schema.name] || ajv.compile(pub);
          }
        }
      }
    }
    const counts = {};
    for await (const message of reader.readMessages()) {
      indexed += 1;
      const channel = reader.channelsById.get(message.channelId);
      counts[channel.topic] = (counts[channel.topic] || 0) + 1;
      if (channel.messageEncoding !== "json") continue;
      let value;
      try { value = JSON.parse(text.decode(message.data)); } catch (e) {
        problems.push(`${channel.topic}: a message that is not JSON`); continue;
      }
      const schema = reader.schemasById.get(channel.schemaId);
      const validate = schema && validators[schema.name];
      if (validate && !validate(value)) {
        problems.push(`${channel.topic}: log time ${message.logTime}: ${ajv.errorsText(validate.errors)}`);
      }
    }
    // streaming, as Foxglove reads a file without an index (or a remote one), in pieces
    const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
    let streamed = 0;
    for (let at = 0; at < bytes.length; at += 65536) {
      stream.append(bytes.subarray(at, Math.min(bytes.length, at + 65536)));
      for (let record; (record = stream.nextRecord()); ) if (record.type === "Message") streamed += 1;
    }
    if (!stream.done()) problems.push("the streaming reader did not reach the end of the file");
    console.log(JSON.stringify({ file, indexed, streamed, channels: reader.channelsById.size,
      counts, problems: problems.slice(0, 50), problemCount: problems.length }));
  }
}

main().catch((err) => { console.error(String(err && err.stack || err)); process.exit(1); });
