// Foxglove's own JSON-schema parser, as the app ships it: parseJsonSchema of its mcap-support
// package, taken at test time out of the published bundle of @foxglove/studio-base (the app's
// core; the function is not published on its own), with @protobufjs/base64 (its only
// dependency). For every JSON channel of each log: the app parses the channel's schema into
// its datatypes, then post-processes every message with it (base64 fields to bytes, ...).
// Used by tests/test_foxglove_official.py.
//
//   node foxglove_parse.js LOG...      (NODE_PATH: node_modules with @foxglove/studio-base,
//                                       @protobufjs/base64, @mcap/core, @mcap/support)
//
// Prints one JSON object per log: {log, channels, messages, problems: [...]}.
"use strict";
const fs = require("fs");
const path = require("path");
const { McapIndexedReader } = require("@mcap/core");
const { loadDecompressHandlers } = require("@mcap/support");
const base64 = require("@protobufjs/base64"); // eslint-disable-line no-unused-vars (used by the parser)

const MARK = "CONCATENATED MODULE: ../mcap-support/src/parseJsonSchema.ts";

function foxgloveParser() {
  const assets = path.join(path.dirname(require.resolve("@foxglove/studio-base/package.json")), "assets");
  for (const name of fs.readdirSync(assets).filter((f) => f.endsWith(".js"))) {
    const text = fs.readFileSync(path.join(assets, name), "utf8");
    const at = text.indexOf(MARK);
    if (at < 0) continue;
    const start = text.indexOf("function parseJsonSchema(", at);
    const end = text.indexOf("// EXTERNAL MODULE:", start);
    const body = text.slice(start, end);
    return new Function("base64", `${body}\nreturn parseJsonSchema;`)(base64);
  }
  throw new Error("parseJsonSchema not found in @foxglove/studio-base");
}

function fileReadable(buf) {
  return { size: async () => BigInt(buf.length),
           read: async (offset, length) => buf.subarray(Number(offset), Number(offset + length)) };
}

async function main() {
  const parseJsonSchema = foxgloveParser();
  const decompressHandlers = await loadDecompressHandlers();
  for (const log of process.argv.slice(2)) {
    const reader = await McapIndexedReader.Initialize({ readable: fileReadable(fs.readFileSync(log)),
                                                        decompressHandlers });
    const problems = [];
    const post = new Map();
    let messages = 0;
    for (const ch of reader.channelsById.values()) {
      if (ch.messageEncoding !== "json") continue;
      const schema = reader.schemasById.get(ch.schemaId);
      try {
        const parsed = parseJsonSchema(JSON.parse(new TextDecoder().decode(schema.data)), schema.name);
        post.set(ch.id, parsed.postprocessValue);
      } catch (err) {
        problems.push(`${ch.topic}: schema ${schema.name}: ${err.message}`);
      }
    }
    for await (const msg of reader.readMessages()) {
      const fn = post.get(msg.channelId);
      if (!fn) continue;
      messages += 1;
      try {
        fn(JSON.parse(new TextDecoder().decode(msg.data)));
      } catch (err) {
        const ch = reader.channelsById.get(msg.channelId);
        if (problems.length < 50) problems.push(`${ch.topic}: message at ${msg.logTime}: ${err.message}`);
      }
    }
    console.log(JSON.stringify({ log, channels: post.size, messages, problems }));
  }
}

main().catch((err) => { console.error(err.stack || String(err)); process.exit(1); });
