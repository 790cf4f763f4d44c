// Runs Foxglove's own channel parser over channels described in a JSON file, as Foxglove does when it
// opens an MCAP file or a WebSocket channel: parseChannel() -> parseJsonSchema() for json/jsonschema.
//
// The parser is the code of @foxglove/mcap-support, which npm has only inside the published bundle of
// @foxglove/studio-base (Foxglove Studio 1.48, the source Lichtblick forked). Its two modules are taken
// from the bundle by their webpack markers and evaluated as they are.
//
// usage: node parse_channels.cjs channels.json  ->  prints a JSON list of results, one per channel
// channels.json: [{topic, schemaName, schemaEncoding, schemaData, messageEncoding, messages: [text],
//                  paths: ["taxels[3].values[10]", ...]}]
"use strict";

const fs = require("fs");
const path = require("path");

const MARKERS = {
  parseJsonSchema: ";// CONCATENATED MODULE: ../mcap-support/src/parseJsonSchema.ts",
  parseChannel: ";// CONCATENATED MODULE: ../mcap-support/src/parseChannel.ts",
};

function findChunk() {
  const assets = path.join(path.dirname(require.resolve("@foxglove/studio-base/package.json")), "assets");
  const candidates = fs
    .readdirSync(assets)
    .filter((name) => name.endsWith(".js"))
    .map((name) => path.join(assets, name))
    .filter((file) => fs.statSync(file).size < 4_000_000);
  for (const file of candidates) {
    const text = fs.readFileSync(file, "utf8");
    if (text.includes(MARKERS.parseJsonSchema) && text.includes(MARKERS.parseChannel)) {
      return text;
    }
  }
  throw new Error(`no chunk of @foxglove/studio-base holds parseChannel and parseJsonSchema (in ${assets})`);
}

function section(text, marker) {
  const start = text.indexOf(marker);
  if (start < 0) {
    throw new Error(`marker not found: ${marker}`);
  }
  const lines = text.slice(start + marker.length).split("\n");
  const body = [];
  for (const line of lines) {
    if (line.startsWith(";// CONCATENATED MODULE") || line.startsWith("// EXTERNAL MODULE")) {
      break;
    }
    body.push(line);
  }
  return body.join("\n");
}

function loadParser() {
  const chunk = findChunk();
  const source =
    section(chunk, MARKERS.parseJsonSchema) +
    "\n" +
    section(chunk, MARKERS.parseChannel) +
    "\nreturn { parseJsonSchema, parseChannel };";
  // eslint-disable-next-line no-new-func
  return new Function("base64", "TextDecoder", source)(require("@protobufjs/base64"), TextDecoder);
}

// Resolve a message path such as "taxels[3].values[10]" the way the Plot panel walks datatypes.
function resolvePath(datatypes, rootType, value, messagePath) {
  const tokens = messagePath.match(/[A-Za-z_][A-Za-z0-9_]*|\[\d+\]/g) ?? [];
  let typeName = rootType;
  let current = value;
  let field;
  for (let i = 0; i < tokens.length; i++) {
    const token = tokens[i];
    if (token.startsWith("[")) {
      if (field == undefined || !field.isArray) {
        return { ok: false, error: `${messagePath}: ${token} indexes a field that is not an array` };
      }
      current = current == undefined ? undefined : current[Number(token.slice(1, -1))];
      field = { ...field, isArray: false };
      continue;
    }
    const datatype = datatypes.get(typeName);
    if (datatype == undefined) {
      return { ok: false, error: `${messagePath}: no datatype ${typeName}` };
    }
    field = datatype.definitions.find((d) => d.name === token && d.isConstant !== true);
    if (field == undefined) {
      return { ok: false, error: `${messagePath}: ${typeName} has no field ${token}` };
    }
    current = current == undefined ? undefined : current[token];
    if (field.isComplex) {
      typeName = field.type;
    }
  }
  if (field == undefined || field.isArray || field.isComplex) {
    return { ok: false, error: `${messagePath}: does not end at a scalar` };
  }
  return { ok: true, type: field.type, value: current };
}

function main() {
  const channels = JSON.parse(fs.readFileSync(process.argv[2], "utf8"));
  const { parseChannel } = loadParser();
  const encoder = new TextEncoder();
  const results = channels.map((channel) => {
    const result = { topic: channel.topic };
    try {
      const parsed = parseChannel({
        messageEncoding: channel.messageEncoding,
        schema: {
          name: channel.schemaName,
          encoding: channel.schemaEncoding,
          data: encoder.encode(channel.schemaData),
        },
      });
      result.ok = true;
      result.datatypes = Object.fromEntries(parsed.datatypes);
      result.decoded = (channel.messages ?? []).map((text) => parsed.deserialize(encoder.encode(text)));
      result.paths = {};
      for (const messagePath of channel.paths ?? []) {
        result.paths[messagePath] = resolvePath(
          parsed.datatypes,
          channel.schemaName,
          result.decoded[0],
          messagePath,
        );
      }
    } catch (error) {
      result.ok = false;
      result.error = String(error && error.message ? error.message : error);
    }
    return result;
  });
  process.stdout.write(JSON.stringify(results));
}

main();
