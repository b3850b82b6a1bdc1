// Foxglove's own WebSocket client (@foxglove/ws-protocol's FoxgloveClient over `ws`) against a
// live `echelon-foxglove`. Run by tests/tests/foxglove_live.rs and `echelon-bench foxglove`.
//
//   node foxglove_client.mjs --url ws://127.0.0.1:8765 --out FILE
//        [--until-frame K] [--seconds S] [--latency]
//
// Connects (retrying for 30 s until the server listens), subscribes to every channel as it is
// advertised, and prints `subscribed TOPIC` on standard output for each. Receives until a clock
// message (`<swarm>/mocap/frame`) with frame >= K arrived, or for S seconds of wall time, then
// writes FILE as JSON: the channels as advertised (topic, encoding, schemaName, schemaEncoding,
// schema) and either every message (topic, logTime, the decoded JSON) or, with --latency, per
// message the receive time minus the message's stamp_wall_ns (both CLOCK_MONOTONIC: Node's
// process.hrtime.bigint() reads it on Linux), ns. Exits 1 on any error.

import { writeFileSync } from "node:fs";
// A CommonJS package: its named exports through the default one.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

// The SDK's server (foxglove 0.30.3) negotiates the spec's current subprotocol names only; the
// messages are those of FoxgloveClient's spec (`foxglove.sdk.v1`: inline schemas).
const SUBPROTOCOL = "foxglove.sdk.v1";
const { FoxgloveClient } = wsProtocol;

function parseArgs(argv) {
  const args = { untilFrame: null, seconds: null, latency: false };
  for (let i = 2; i < argv.length; i++) {
    const a = argv[i];
    const next = () => {
      if (i + 1 >= argv.length) throw new Error(`${a} needs a value`);
      return argv[++i];
    };
    if (a === "--url") args.url = next();
    else if (a === "--out") args.out = next();
    else if (a === "--until-frame") args.untilFrame = Number(next());
    else if (a === "--seconds") args.seconds = Number(next());
    else if (a === "--latency") args.latency = true;
    else throw new Error(`unknown argument ${a}`);
  }
  if (!args.url || !args.out) throw new Error("--url and --out are required");
  if (args.untilFrame === null && args.seconds === null) {
    throw new Error("--until-frame or --seconds is required");
  }
  return args;
}

function fail(e) {
  console.error(`foxglove_client: ${e && e.stack ? e.stack : e}`);
  process.exit(1);
}

// A client on a new socket, retried every 100 ms until the server listens or `deadline`.
function connect(url, deadline, setUp) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(url, [SUBPROTOCOL]);
    // The client listens from the start: the server advertises its channels at once.
    const client = new FoxgloveClient({ ws });
    let open = false;
    setUp(client);
    ws.once("open", () => {
      open = true;
      resolve(client);
    });
    ws.once("error", (e) => {
      if (open) return;
      if (Date.now() > deadline) reject(new Error(`cannot connect to ${url}: ${e.message}`));
      else setTimeout(() => connect(url, deadline, setUp).then(resolve, reject), 100);
    });
  });
}

async function main() {
  const args = parseArgs(process.argv);
  const channels = new Map(); // id -> channel
  const bySubscription = new Map(); // subscription id -> channel
  const messages = [];
  const latencies = [];
  const decoder = new TextDecoder();
  let done = false;
  let started = null;
  let resubscribed = 0; // subscriptions the server refused and we sent again

  let client = null;
  let connected = false;
  const finish = () => {
    if (done) return;
    done = true;
    const out = {
      channels: [...channels.values()].map((c) => ({
        topic: c.topic,
        encoding: c.encoding,
        schemaName: c.schemaName,
        schemaEncoding: c.schemaEncoding,
        schema: c.schema,
      })),
    };
    out.resubscribed = resubscribed;
    if (args.latency) out.latency_ns = latencies;
    else out.messages = messages;
    writeFileSync(args.out, JSON.stringify(out));
    client.close();
    process.exit(0);
  };

  const setUp = (c) => {
    client = c;
    // Before the socket opened, an error is a retry (connect), not a failure.
    c.on("error", (e) => {
      if (connected) fail(e);
    });
    c.on("close", () => {
      if (connected && !done) fail(new Error("the server closed the connection"));
    });
    c.on("advertise", (advertised) => {
      for (const ch of advertised) {
        channels.set(ch.id, ch);
        bySubscription.set(c.subscribe(ch.id), ch);
        console.log(`subscribed ${ch.topic}`);
      }
    });
    // The Foxglove SDK (0.30.3) sends a channel's advertisement before it records the channel
    // for this client: a subscription sent at once to a channel made while we are connected
    // can be refused ("Unknown channel ID: N"). A client that wants the channel asks again.
    c.on("status", ({ message }) => {
      const unknown = /Unknown channel ID: (\d+)/.exec(message ?? "");
      if (!unknown) return;
      const ch = channels.get(Number(unknown[1]));
      if (!ch) return;
      resubscribed += 1;
      setTimeout(() => {
        if (!done) bySubscription.set(c.subscribe(ch.id), ch);
      }, 20);
    });
    c.on("message", ({ subscriptionId, timestamp, data }) => {
      const received = process.hrtime.bigint();
      const channel = bySubscription.get(subscriptionId);
      if (!channel || done) return;
      const text = decoder.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
      const json = JSON.parse(text);
      if (args.latency) {
        // stamp_wall_ns exceeds 2^53 only after 104 days of uptime; its text is exact anyway.
        // The scene channels (/tf, /scene, ...) are built by the server and carry no stamp:
        // the latency is that of the bus's own samples.
        const stamp = /"stamp_wall_ns":(\d+)/.exec(text);
        if (stamp) latencies.push(Number(received - BigInt(stamp[1])));
      } else {
        messages.push({ topic: channel.topic, logTime: timestamp.toString(), json: text });
      }
      if (started === null) {
        started = Date.now();
        if (args.seconds !== null) setTimeout(finish, args.seconds * 1000);
      }
      if (
        args.untilFrame !== null &&
        channel.topic.endsWith("/mocap/frame") &&
        json.frame >= args.untilFrame
      ) {
        finish();
      }
    });
  };
  await connect(args.url, Date.now() + 30_000, setUp);
  connected = true;
}

main().catch(fail);
