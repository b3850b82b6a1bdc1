#!/usr/bin/env node
// Validates Echelon's foxglove.* messages against Foxglove's official JSON Schemas
// (@foxglove/schemas, pinned in package.json; its `@foxglove/schemas/jsonschema` export holds
// them as objects, draft-07: no `$schema` keyword, so Ajv's default draft-07 class), and against
// the schema the recording registered for them (ours, draft-07 too).
//
// Usage: node validate.cjs SAMPLES.json
//   SAMPLES.json: [{ "topic", "schema_name", "schema" (our JSON Schema text), "message" }]
// Prints one line per schema with the number of valid messages; exits 1 when any message is
// invalid (printing Ajv's errors), when there are no samples, or when a schema name is not an
// official one.
"use strict";
const fs = require("fs");
const Ajv = require("ajv").default;
const official = require("@foxglove/schemas/jsonschema");

const file = process.argv[2];
if (!file) {
  console.error("usage: node validate.cjs SAMPLES.json");
  process.exit(2);
}
const samples = JSON.parse(fs.readFileSync(file, "utf8"));
if (!Array.isArray(samples) || samples.length === 0) {
  console.error(`${file}: no samples`);
  process.exit(1);
}
// strict: true (Ajv's default is "log"): an unknown keyword or a type/keyword mismatch in a
// schema is an error, for Foxglove's schemas and ours alike. allErrors: every error is shown.
const ajv = new Ajv({ strict: true, allErrors: true });
const officialValidators = new Map();
const oursValidators = new Map();
let bad = 0;
const counts = {};
for (const s of samples) {
  const short = s.schema_name.replace(/^foxglove\./, "");
  if (!s.schema_name.startsWith("foxglove.") || !(short in official)) {
    console.error(`${s.topic}: ${s.schema_name} is not a schema of @foxglove/schemas`);
    bad++;
    continue;
  }
  if (!officialValidators.has(short)) {
    officialValidators.set(short, ajv.compile(official[short]));
  }
  if (!oursValidators.has(s.schema_name)) {
    const ours = JSON.parse(s.schema);
    delete ours.$schema; // draft-07 declared; this Ajv instance is draft-07
    oursValidators.set(s.schema_name, ajv.compile(ours));
  }
  for (const [which, validate] of [
    ["official", officialValidators.get(short)],
    ["ours", oursValidators.get(s.schema_name)],
  ]) {
    if (!validate(s.message)) {
      bad++;
      console.error(
        `INVALID (${which} ${s.schema_name}) on ${s.topic}: ${ajv.errorsText(validate.errors)}\n` +
          JSON.stringify(s.message).slice(0, 400),
      );
    }
  }
  counts[s.schema_name] = (counts[s.schema_name] || 0) + 1;
}
for (const [name, n] of Object.entries(counts)) {
  console.log(`${name}: ${n} messages checked`);
}
if (bad > 0) {
  console.error(`${bad} invalid`);
  process.exit(1);
}
console.log(`all ${samples.length} valid`);
