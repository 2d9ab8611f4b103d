// The watercraft shore console: one WebSocket to the shore process (see server.py).
'use strict';

const PING_MS = 100;
const STEP = 0.1;
const $ = (id) => document.getElementById(id);
let ws = null;
let state = null;
let commanded = { surge: 0, yaw: 0 };
let imageUrl = null;
let confirming = false;

function send(message) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message));
}

function connect() {
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'blob';
  ws.onopen = () => { setPill('connection', 'ok', 'connected'); ping(); };
  ws.onclose = () => {
    setPill('connection', 'bad', 'disconnected: the boat is being killed');
    setTimeout(connect, 1000);
  };
  ws.onmessage = (event) => {
    if (typeof event.data !== 'string') { showImage(event.data); return; }
    const message = JSON.parse(event.data);
    if (message.type === 'state') render(message);
    else if (message.type === 'rearm_result') {
      $('rearm-result').textContent = message.ok ? message.text : 'refused: ' + message.text;
    }
  };
}

function ping() { send({ type: 'ping', visible: document.visibilityState === 'visible' }); }
setInterval(ping, PING_MS);
document.addEventListener('visibilitychange', ping);

function setPill(id, kind, text) {
  const el = $(id);
  el.className = 'pill ' + kind;
  el.textContent = text;
}

function showImage(blob) {
  window.framesShown = (window.framesShown || 0) + 1;
  const url = URL.createObjectURL(blob);
  $('image').src = url;
  if (imageUrl) URL.revokeObjectURL(imageUrl);
  imageUrl = url;
}

function fmtAge(age) {
  if (age === null || age === undefined) return 'never';
  return age < 10 ? `${age.toFixed(1)} s ago` : `${Math.round(age)} s ago`;
}

function aged(id, item, text) {
  const el = $(id);
  el.textContent = item.value === null || item.value === undefined ? '–' : text;
  el.classList.toggle('stale-value', item.stale);
  const ageEl = $(id + '-age');
  if (ageEl) ageEl.textContent = item.stale ? `stale, ${fmtAge(item.age_s)}` : fmtAge(item.age_s);
}

function render(s) {
  state = s;
  const killed = s.killed;
  const el = $('state');
  if (killed.value === null) { el.className = 'state unknown'; el.textContent = 'NO BOAT'; }
  else if (killed.stale) { el.className = 'state stale'; el.textContent = `STALE (${fmtAge(killed.age_s)})`; }
  else if (killed.value) { el.className = 'state killed'; el.textContent = 'KILLED'; }
  else { el.className = 'state armed'; el.textContent = 'ARMED'; }
  $('causes').textContent = killed.value && s.kill_causes.length ? 'causes: ' + s.kill_causes.join('; ') : '';
  $('blockers').textContent = s.rearm_blockers.length ? 're-arm blocked: ' + s.rearm_blockers.join('; ') : '';
  $('rearm').disabled = !(s.rearm_possible && killed.value);
  if (killed.value && (commanded.surge !== 0 || commanded.yaw !== 0)) neutral();

  setPill('heartbeat', s.heartbeat.on ? 'ok' : 'bad',
          s.heartbeat.on ? 'heartbeat on' : 'heartbeat OFF: ' + s.heartbeat.reason);
  const link = s.link;
  setPill('link', link.stale ? 'bad' : (link.loss > 0.1 ? 'warn' : 'ok'),
          link.stale ? `link lost (${fmtAge(link.last_message_age_s)})` : 'link ok');
  aged('heading', s.heading_deg, `${s.heading_deg.value} °`);
  aged('attitude', s.roll_deg, `${s.roll_deg.value} ° / ${s.pitch_deg.value} °`);
  const d = s.detents.value || [];
  aged('detents', s.detents, `${d[0] ?? '–'} / ${d[1] ?? '–'}`);
  $('link-quality').textContent =
    `${link.loss === null ? '–' : (100 * link.loss).toFixed(1) + ' %'} / ` +
    `${link.latency_ms === null ? '–' : link.latency_ms + ' ms'}`;
  $('link-age').textContent = fmtAge(link.last_message_age_s);
  $('relay-row').hidden = s.relay_closed === null;
  if (s.relay_closed !== null) {
    $('relay-state').textContent = s.relay_closed ? 'CLOSED' : 'OPEN (boat held killed)';
    $('relay').textContent = s.relay_closed ? 'open relay' : 'close relay';
  }
  $('sent-surge').textContent = s.driving.surge.toFixed(1);
  $('sent-yaw').textContent = s.driving.yaw.toFixed(1);
  $('drive-state').textContent = s.drive.text;
  $('drive-state').className = s.drive.ready ? 'ok' : 'waiting';

  const frame = document.querySelector('.frame');
  frame.classList.toggle('has-image', s.image.frames > 0);
  frame.classList.toggle('stale', s.image.stale);
  $('no-image').textContent = s.image.frames > 0 ? `picture stale (${fmtAge(s.image.age_s)})` : 'no picture from the boat';
  $('image-age').textContent = s.image.frames > 0 ? fmtAge(s.image.age_s) : '';

  const obs = s.obstacles;
  $('obstacles-age').textContent = obs.stale ? `stale, ${fmtAge(obs.age_s)}` : fmtAge(obs.age_s);
  const list = $('obstacles');
  list.innerHTML = '';
  for (const o of obs.value || []) {
    const li = document.createElement('li');
    li.textContent = `${o.range_m} m at ${o.from_north_deg === null ? o.bearing_deg + '° rel' : 'N' + String(Math.round(o.from_north_deg)).padStart(3, '0')}`;
    if (obs.stale) li.className = 'stale-value';
    list.appendChild(li);
  }
  drawPolar(obs.value || [], s.heading_deg.value, obs.stale);

  const body = $('diagnostics').tBodies[0];
  body.innerHTML = '';
  for (const d of s.diagnostics) {
    const tr = document.createElement('tr');
    if (d.stale) tr.className = 'stale';
    tr.innerHTML = '<td></td><td></td><td></td><td class="age"></td>';
    tr.cells[0].textContent = d.name;
    tr.cells[1].textContent = d.level;
    tr.cells[1].className = 'level-' + d.level;
    tr.cells[2].textContent = d.message;
    tr.cells[3].textContent = fmtAge(d.age_s);
    body.appendChild(tr);
  }
  const messages = $('messages');
  messages.innerHTML = '';
  for (const m of s.statustext.slice().reverse()) {
    const li = document.createElement('li');
    li.textContent = `${m.text} (${fmtAge(m.age_s)})`;
    messages.appendChild(li);
  }
}

function drawPolar(obstacles, heading, stale) {
  const canvas = $('polar');
  const ctx = canvas.getContext('2d');
  const w = canvas.width, h = canvas.height, cx = w / 2, cy = h / 2, r = w / 2 - 14;
  const maxRange = 100;
  const radius = (range) => r * Math.min(1, Math.sqrt(range / maxRange));
  ctx.clearRect(0, 0, w, h);
  ctx.strokeStyle = '#30363d'; ctx.fillStyle = '#8b98a5'; ctx.font = '11px sans-serif';
  for (const ring of [10, 30, 100]) {
    ctx.beginPath(); ctx.arc(cx, cy, radius(ring), 0, 2 * Math.PI); ctx.stroke();
    ctx.fillText(`${ring} m`, cx + 3, cy - radius(ring) + 12);
  }
  ctx.fillText('N', cx - 4, 11);
  if (heading !== null && heading !== undefined) {
    const a = (heading - 90) * Math.PI / 180;
    ctx.strokeStyle = '#58a6ff'; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(cx + r * Math.cos(a), cy + r * Math.sin(a)); ctx.stroke();
    ctx.lineWidth = 1;
  }
  ctx.fillStyle = stale ? '#8b98a5' : '#f85149';
  for (const o of obstacles) {
    const bearing = o.from_north_deg === null ? o.bearing_deg : o.from_north_deg;
    const a = (bearing - 90) * Math.PI / 180, rr = radius(o.range_m);
    ctx.beginPath(); ctx.arc(cx + rr * Math.cos(a), cy + rr * Math.sin(a), 5, 0, 2 * Math.PI); ctx.fill();
  }
  ctx.fillStyle = '#e6edf3';
  ctx.beginPath(); ctx.arc(cx, cy, 3, 0, 2 * Math.PI); ctx.fill();
}

function showCommanded() {
  $('cmd-surge').textContent = commanded.surge.toFixed(1);
  $('cmd-yaw').textContent = commanded.yaw.toFixed(1);
}

function drive(dSurge, dYaw) {
  const clamp = (v) => Math.max(-1, Math.min(1, Math.round(v * 10) / 10));
  commanded = { surge: clamp(commanded.surge + dSurge), yaw: clamp(commanded.yaw + dYaw) };
  showCommanded();
  send({ type: 'drive', surge: commanded.surge, yaw: commanded.yaw });
}

function neutral() {
  commanded = { surge: 0, yaw: 0 };
  showCommanded();
  send({ type: 'neutral' });
}

function kill() {
  send({ type: 'kill' });
  window.lastKillAt = Date.now();       // read by the console bench (press to the wire)
  commanded = { surge: 0, yaw: 0 };
  showCommanded();
}

// A confirmation inside the page: a blocking confirm() would stop the pings and so the
// heartbeat, and the boat would kill itself while the operator reads the question.
function askRearm() {
  if ($('rearm').disabled || confirming) return;
  confirming = true;
  const box = document.createElement('div');
  box.id = 'confirm';
  box.className = 'result';
  box.innerHTML = 'Re-arm the boat? <button id="confirm-yes">yes, re-arm</button> <button id="confirm-no">no</button>';
  $('rearm-result').replaceChildren(box);
  $('confirm-yes').onclick = () => { confirming = false; $('rearm-result').textContent = 're-arming…'; neutral(); send({ type: 'rearm' }); };
  $('confirm-no').onclick = () => { confirming = false; $('rearm-result').textContent = ''; };
}

$('kill').addEventListener('pointerdown', (e) => { e.preventDefault(); kill(); });
$('kill').addEventListener('click', (e) => e.preventDefault());
$('rearm').addEventListener('click', askRearm);
$('relay').addEventListener('click', () => {
  if (state && state.relay_closed !== null) send({ type: 'relay', closed: !state.relay_closed });
});

document.addEventListener('keydown', (e) => {
  if (e.code === 'Space') { e.preventDefault(); kill(); return; }
  if (e.repeat && !e.key.startsWith('Arrow')) return;
  switch (e.key) {
    case 'ArrowUp': e.preventDefault(); drive(STEP, 0); break;
    case 'ArrowDown': e.preventDefault(); drive(-STEP, 0); break;
    case 'ArrowLeft': e.preventDefault(); drive(0, STEP); break;
    case 'ArrowRight': e.preventDefault(); drive(0, -STEP); break;
    case 'x': case 'Escape': neutral(); break;
    case 'r': askRearm(); break;
  }
});
window.addEventListener('blur', neutral);

connect();
