// Checks the bytes mavloc-localize sent to the autopilot with an independent
// MAVLink implementation (node-mavlink): every packet's CRC is valid and
// every byte belongs to a packet; the HEARTBEATs, the announced origin and
// one pose message per poses.csv row with a pose, whose fields equal the
// row's (positions relative to the origin, covariance, attitude, times
// increasing).
//
//   node check_capture.js CAPTURE POSES_CSV odometry|vision|gps
//
// CAPTURE: the datagrams received from mavloc-localize, concatenated.
// Prints one line per failed check and a closing count; exit status 1 if
// any check failed.
'use strict';

const fs = require('fs');
const { MavLinkPacketSplitter, MavLinkPacketParser, minimal, common } = require('node-mavlink');

const [capturePath, posesPath, mode] = process.argv.slice(2);
if (!capturePath || !posesPath || !['odometry', 'vision', 'gps'].includes(mode)) {
  console.error('usage: node check_capture.js CAPTURE POSES_CSV odometry|vision|gps');
  process.exit(2);
}

let passed = 0;
let failed = 0;
function check(ok, what) {
  if (ok) {
    passed++;
  } else {
    failed++;
    if (failed <= 40) console.log('FAILED: ' + what);
  }
}
function near(a, b, tol, what) {
  check(Math.abs(a - b) <= tol, `${what}: ${a} vs ${b} (tolerance ${tol})`);
}

// ---- poses.csv ----
function readPoses(path) {
  const lines = fs.readFileSync(path, 'utf8').trim().split('\n');
  const head = lines[0].split(',');
  return lines.slice(1).map((line) => {
    const cells = line.split(',');
    const row = {};
    head.forEach((name, i) => { row[name] = cells[i]; });
    return row;
  });
}
const rows = readPoses(posesPath).filter((r) => r.status === 'ok' && r.E !== '');
const num = (r, k) => Number(r[k]);

// ---- the capture through node-mavlink ----
const REGISTRY = { ...minimal.REGISTRY, ...common.REGISTRY };
const capture = fs.readFileSync(capturePath);
const splitter = new MavLinkPacketSplitter();
const parser = new MavLinkPacketParser();
const messages = [];
let packetBytes = 0;
splitter.on('data', (chunk) => { packetBytes += chunk.buffer.length; });
splitter.pipe(parser);
parser.on('data', (packet) => {
  const clazz = REGISTRY[packet.header.msgid];
  if (!clazz) {
    messages.push({ name: 'unknown', id: packet.header.msgid, header: packet.header });
    return;
  }
  messages.push({ name: clazz.MSG_NAME, header: packet.header, data: packet.protocol.data(packet.payload, clazz) });
});
parser.on('end', () => {
  try {
    checkAll();
  } catch (e) {
    check(false, 'exception: ' + (e && e.stack ? e.stack : e));
  }
  console.log(`${mode}: ${messages.length} packets, ${rows.length} poses`);
  console.log(`${passed} passed, ${failed} failed`);
  process.exit(failed === 0 ? 0 : 1);
});
splitter.end(capture);

function byName(name) { return messages.filter((m) => m.name === name); }

// Z-Y-X yaw of a (w, x, y, z) quaternion, degrees.
function yawOfQuaternion(q) {
  const [w, x, y, z] = q;
  return (Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) * 180) / Math.PI;
}
function wrap180(d) {
  let a = d % 360;
  if (a > 180) a -= 360;
  if (a <= -180) a += 360;
  return a;
}

// The grid-to-true rotation the link used, from all the position steps:
// NED (x, y) = R(gamma) (N - N0, E - E0).
function fitConvergence(pairs) {
  let s = 0;
  let c = 0;
  for (const { n, e, x, y } of pairs) {
    // x = n cos g + e sin g ; y = -n sin g + e cos g
    c += x * n + y * e;
    s += x * e - y * n;
  }
  return Math.atan2(s, c);
}

function checkPositions(poseMessages, origin, xyz) {
  const pairs = poseMessages.map((m, i) => {
    const r = rows[i];
    return { n: num(r, 'N') - origin.N, e: num(r, 'E') - origin.E, u: num(r, 'U') - origin.U, ...xyz(m) };
  });
  const gamma = fitConvergence(pairs);
  check(Math.abs(gamma) < (2 * Math.PI) / 180, `convergence ${(gamma * 180) / Math.PI} deg is below 2 deg`);
  for (const [i, p] of pairs.entries()) {
    const x = p.n * Math.cos(gamma) + p.e * Math.sin(gamma);
    const y = -p.n * Math.sin(gamma) + p.e * Math.cos(gamma);
    // float32 positions of up to a few hundred metres: 1e-4 m resolution
    near(p.x, x, 2e-3, `pose ${i} north`);
    near(p.y, y, 2e-3, `pose ${i} east`);
    near(p.z, -p.u, 2e-3, `pose ${i} down`);
  }
  return gamma;
}

function checkCovariance(cov, r, i) {
  const k = Math.PI / 180;
  const rel = (a, b, what) => near(a, b, 1e-5 * Math.max(1e-6, Math.abs(b)) + 1e-9, `pose ${i} ${what}`);
  rel(cov[0] + cov[6], num(r, 'cov_EE') + num(r, 'cov_NN'), 'horizontal variance');
  rel(cov[11], num(r, 'cov_UU'), 'down variance');
  rel(cov[20], num(r, 'cov_yawyaw') * k * k, 'yaw variance');
  check(cov[15] > 0 && cov[18] > 0, `pose ${i} roll/pitch variances positive`);
}

function checkTimes(times, what) {
  for (let i = 1; i < times.length; i++) check(times[i] > times[i - 1], `${what} ${i} time increases`);
  times.forEach((t, i) => near(t, num(rows[i], 't_s') * 1e6, 60, `${what} ${i} time_usec = t_s`));
}

function checkAll() {
  // Every byte is a packet with a valid CRC.
  check(splitter.invalidPackages === 0, `no packet with a bad CRC (${splitter.invalidPackages})`);
  check(splitter.unknownPackagesCount === 0, `no unknown packet (${splitter.unknownPackagesCount})`);
  check(packetBytes === capture.length, `all ${capture.length} bytes are packets (${packetBytes})`);
  check(messages.every((m) => m.header.magic === 0xfd), 'all packets are MAVLink 2');
  check(messages.every((m) => m.header.compid === 197), 'component id 197 (MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)');
  for (let i = 1; i < messages.length; i++)
    check(messages[i].header.seq === ((messages[i - 1].header.seq + 1) & 0xff), `sequence ${i} counts up`);

  const heartbeats = byName('HEARTBEAT');
  check(heartbeats.length >= 2, `HEARTBEATs sent (${heartbeats.length})`);
  for (const h of heartbeats) {
    check(h.data.type === 18 && h.data.autopilot === 8, 'HEARTBEAT: onboard controller, no autopilot');
    check(h.data.systemStatus === 3 || h.data.systemStatus === 4, 'HEARTBEAT: standby or active');
  }
  check(heartbeats.some((h) => h.data.systemStatus === 4), 'HEARTBEAT: active while localizing');
  // The stand-in autopilot is system 7: mavloc takes its id once it has heard it.
  check(messages[messages.length - 1].header.sysid === 7, 'the autopilot system id is adopted');

  const origins = byName('SET_GPS_GLOBAL_ORIGIN');
  check(origins.length >= 1, 'the origin is announced with SET_GPS_GLOBAL_ORIGIN');
  check(rows.length >= 10, `enough poses to compare (${rows.length})`);
  if (origins.length === 0 || rows.length === 0) return;
  const first = rows[0];
  const o = origins[0].data;
  near(o.latitude, Math.round(num(first, 'lat') * 1e7), 1, 'origin latitude = first pose');
  near(o.longitude, Math.round(num(first, 'lon') * 1e7), 1, 'origin longitude = first pose');
  near(o.altitude, Math.round(num(first, 'U') * 1000), 1, 'origin altitude = first pose U');
  const origin = { E: num(first, 'E'), N: num(first, 'N'), U: num(first, 'U') };

  if (mode === 'odometry') {
    const odo = byName('ODOMETRY');
    check(odo.length === rows.length, `one ODOMETRY per pose (${odo.length} vs ${rows.length})`);
    const n = Math.min(odo.length, rows.length);
    const used = odo.slice(0, n);
    const gamma = checkPositions(used, origin, (m) => ({ x: m.data.x, y: m.data.y, z: m.data.z }));
    checkTimes(used.map((m) => Number(m.data.timeUsec)), 'ODOMETRY');
    let reset = 0;
    used.forEach((m, i) => {
      const d = m.data;
      const r = rows[i];
      check(d.frameId === 20 && d.childFrameId === 12, `ODOMETRY ${i}: LOCAL_FRD / BODY_FRD`);
      check(d.estimatorType === 2, `ODOMETRY ${i}: estimator VISION`);
      check(d.quality >= 1 && d.quality <= 100, `ODOMETRY ${i}: quality ${d.quality} in 1..100`);
      const qn = Math.hypot(...d.q);
      near(qn, 1, 1e-5, `ODOMETRY ${i} |q|`);
      near(wrap180(yawOfQuaternion(d.q) - (num(r, 'yaw_deg') - (gamma * 180) / Math.PI)), 0, 0.01, `ODOMETRY ${i} yaw`);
      checkCovariance(d.poseCovariance, r, i);
      check(d.resetCounter >= reset, `ODOMETRY ${i}: reset counter never goes down`);
      reset = d.resetCounter;
      const velocityKnown = !Number.isNaN(d.velocityCovariance[0]);
      if (velocityKnown) check(Number.isFinite(d.vx) && d.velocityCovariance[0] > 0, `ODOMETRY ${i}: velocity with its variance`);
    });
  } else if (mode === 'vision') {
    const vpe = byName('VISION_POSITION_ESTIMATE');
    check(vpe.length === rows.length, `one VISION_POSITION_ESTIMATE per pose (${vpe.length} vs ${rows.length})`);
    const used = vpe.slice(0, Math.min(vpe.length, rows.length));
    const gamma = checkPositions(used, origin, (m) => ({ x: m.data.x, y: m.data.y, z: m.data.z }));
    checkTimes(used.map((m) => Number(m.data.usec)), 'VISION_POSITION_ESTIMATE');
    used.forEach((m, i) => {
      near(wrap180((m.data.yaw * 180) / Math.PI - (num(rows[i], 'yaw_deg') - (gamma * 180) / Math.PI)), 0, 0.01,
        `VISION_POSITION_ESTIMATE ${i} yaw`);
      checkCovariance(m.data.covariance, rows[i], i);
    });
  } else {
    const gps = byName('GPS_INPUT');
    check(gps.length === rows.length, `one GPS_INPUT per pose (${gps.length} vs ${rows.length})`);
    const used = gps.slice(0, Math.min(gps.length, rows.length));
    checkTimes(used.map((m) => Number(m.data.timeUsec)), 'GPS_INPUT');
    used.forEach((m, i) => {
      const d = m.data;
      const r = rows[i];
      near(d.lat, Math.round(num(r, 'lat') * 1e7), 1, `GPS_INPUT ${i} lat`);
      near(d.lon, Math.round(num(r, 'lon') * 1e7), 1, `GPS_INPUT ${i} lon`);
      near(d.alt, num(r, 'U'), 2e-3, `GPS_INPUT ${i} alt`);
      check(d.fixType === (r.source === 'global' ? 3 : 2), `GPS_INPUT ${i}: fix 3 for a global fix, 2 tracked`);
      near(d.horizAccuracy, Math.sqrt(num(r, 'cov_EE') + num(r, 'cov_NN')), 1e-4, `GPS_INPUT ${i} horizontal accuracy`);
      near(d.vertAccuracy, Math.sqrt(num(r, 'cov_UU')), 1e-4, `GPS_INPUT ${i} vertical accuracy`);
      check(d.timeWeek > 2000 && d.timeWeekMs < 604800000, `GPS_INPUT ${i}: GPS week ${d.timeWeek}`);
      check(d.yaw >= 1 && d.yaw <= 36000, `GPS_INPUT ${i}: yaw ${d.yaw} cdeg (0 = none)`);
      near(wrap180(d.yaw / 100 - num(r, 'yaw_deg')), 0, 2, `GPS_INPUT ${i} yaw near the grid yaw`);
    });
  }
}
