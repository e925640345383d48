// The dashboard page. It keeps its own copy of every run, applies the board's updates to it (the
// first from /api/state.js, loaded before this script so that the page is complete when it has
// loaded, then server-sent events from /api/events) and draws the selected run.
//
// Everything shown comes from the bus and is untrusted: it is only ever set as text
// (textContent) or as numbers in SVG attributes, never as markup.
'use strict';

(function () {
  const SVG = 'http://www.w3.org/2000/svg';
  const COLOURS = ['#0969da', '#cf222e', '#1a7f37', '#9a6700', '#8250df', '#bf3989', '#1b7c83', '#953800'];

  // run id -> { summary, history: Map(island -> { g, best, mean, diversity }), pareto: { g, hypervolume, front } }
  const runs = new Map();
  let connection = null;
  let ignored = null;
  let live = false;
  const trace = { run: null, genes: null, busy: false, last: 0 };

  // ---- the model ----

  function apply(update) {
    connection = update.connection;
    ignored = update.ignored;
    const ids = new Set(update.run_ids);
    for (const id of Array.from(runs.keys())) {
      if (!ids.has(id)) runs.delete(id);
    }
    for (const summary of update.runs) {
      const history = summary.history;
      delete summary.history;
      let run = runs.get(summary.id);
      if (!run) {
        run = { summary: null, history: new Map(), pareto: emptyPareto() };
        runs.set(summary.id, run);
      }
      run.summary = summary;
      if (history.reset) {
        run.history = new Map();
        run.pareto = emptyPareto();
      }
      // A run of several objectives: the run's hypervolume and front size per generation.
      const p = history.pareto;
      for (let k = 0; k < p.g.length; k++) {
        if (run.pareto.g.length && p.g[k] <= run.pareto.g[run.pareto.g.length - 1]) continue;
        run.pareto.g.push(p.g[k]);
        run.pareto.hypervolume.push(p.hypervolume[k]);
        run.pareto.front.push(p.front[k]);
      }
      for (const s of history.islands) {
        let series = run.history.get(s.island);
        if (!series) {
          series = { g: [], best: [], mean: [], diversity: [] };
          run.history.set(s.island, series);
        }
        for (let k = 0; k < s.g.length; k++) {
          // Within an island generations only move on; a reset sends everything again.
          if (series.g.length && s.g[k] <= series.g[series.g.length - 1]) continue;
          series.g.push(s.g[k]);
          series.best.push(s.best[k]);
          series.mean.push(s.mean[k]);
          series.diversity.push(s.diversity[k]);
        }
      }
    }
  }

  function emptyPareto() {
    return { g: [], hypervolume: [], front: [] };
  }

  function selectedId() {
    const m = /^#run=(.+)$/.exec(window.location.hash);
    if (m) {
      const id = decodeURIComponent(m[1]);
      if (runs.has(id)) return id;
    }
    // The first run still going, else the one started last.
    const all = Array.from(runs.values()).map((r) => r.summary);
    const going = all.filter((s) => s.state === 'running' || s.state === 'waiting');
    const pool = going.length ? going : all;
    pool.sort((a, b) => (b.started_unix_s || 0) - (a.started_unix_s || 0) || (a.id < b.id ? -1 : 1));
    return pool.length ? pool[0].id : null;
  }

  // ---- formatting ----

  function fmt(x) {
    if (x === null || x === undefined || Number.isNaN(x)) return '\u2014';
    const a = Math.abs(x);
    if (a !== 0 && (a >= 1e6 || a < 1e-3)) return x.toExponential(4);
    return String(Number(x.toPrecision(6)));
  }

  // A tick label: short.
  function tick(x) {
    if (x === 0) return '0';
    const a = Math.abs(x);
    if (a >= 1e5 || a < 1e-2) return x.toExponential(2);
    return String(Number(x.toPrecision(4)));
  }

  function count(n) {
    return n === null || n === undefined ? '\u2014' : Number(n).toLocaleString('en-US');
  }

  function duration(s) {
    if (s === null || s === undefined || !Number.isFinite(s)) return '\u2014';
    if (s < 60) return s.toFixed(s < 10 ? 1 : 0) + ' s';
    if (s < 3600) return Math.floor(s / 60) + ' min ' + Math.round(s % 60) + ' s';
    return Math.floor(s / 3600) + ' h ' + Math.round((s % 3600) / 60) + ' min';
  }

  function time(unix) {
    if (!unix) return '\u2014';
    const d = new Date(unix * 1000);
    const p = (n) => String(n).padStart(2, '0');
    return d.getFullYear() + '-' + p(d.getMonth() + 1) + '-' + p(d.getDate()) + ' ' + p(d.getHours()) + ':' + p(d.getMinutes()) + ':' + p(d.getSeconds());
  }

  // ---- DOM helpers (text only) ----

  function $(id) {
    return document.getElementById(id);
  }

  function setText(id, text) {
    $(id).textContent = text;
  }

  function cell(text, cls) {
    const td = document.createElement('td');
    td.textContent = text;
    if (cls) td.className = cls;
    return td;
  }

  function fill(tableId, rows) {
    const body = $(tableId).tBodies[0];
    body.replaceChildren(...rows);
  }

  function row(cells, attrs) {
    const tr = document.createElement('tr');
    for (const c of cells) tr.appendChild(c);
    for (const [k, v] of Object.entries(attrs || {})) tr.setAttribute(k, String(v));
    return tr;
  }

  function svg(tag, attrs, text) {
    const e = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, String(v));
    if (text !== undefined) e.textContent = text;
    return e;
  }

  // ---- charts, drawn by hand ----

  // Lines of (x, y) on one plot; y may hold nulls (a gap). `lines`: [{ label, x, y, colour, attrs,
  // dots }], drawn as a path, or with `dots` as a dot per point (a scatter).
  // With `opts.log`, y is drawn on a log scale when it is positive and spans three decades;
  // `opts.xlabel` and `opts.ylabel` name the axes.
  function chart(id, lines, opts) {
    const el = $(id);
    const [, , W, H] = el.getAttribute('viewBox').split(' ').map(Number);
    // Room for the axes' names when there are any.
    const m = { l: opts.ylabel ? 76 : 62, r: 12, t: 10, b: opts.xlabel ? 40 : 26 };
    // Loops, not Math.min(...xs): a long history would overflow the argument list.
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (const line of lines) {
      for (let k = 0; k < line.x.length; k++) {
        const y = line.y[k];
        if (y === null || !Number.isFinite(y)) continue;
        x0 = Math.min(x0, line.x[k]);
        x1 = Math.max(x1, line.x[k]);
        y0 = Math.min(y0, y);
        y1 = Math.max(y1, y);
      }
    }
    const empty = x0 === Infinity;
    const log = !empty && opts.log && y0 > 0 && y1 / y0 >= 1000;
    const f = log ? Math.log10 : (y) => y;
    const children = [];
    if (empty) {
      children.push(svg('text', { x: W / 2, y: H / 2, 'text-anchor': 'middle', class: 'tick' }, 'no data yet'));
      x0 = 0;
      x1 = 1;
      y0 = 0;
      y1 = 1;
    }
    y0 = f(y0);
    y1 = f(y1);
    if (!(x1 > x0)) x1 = x0 + 1;
    if (!(y1 > y0)) {
      const pad = Math.abs(y0) * 0.05 || 1;
      y0 -= pad;
      y1 += pad;
    }
    const px = (x) => m.l + ((x - x0) / (x1 - x0)) * (W - m.l - m.r);
    const py = (y) => H - m.b - ((f(y) - y0) / (y1 - y0)) * (H - m.t - m.b);
    if (!empty) {
      for (let i = 0; i <= 4; i++) {
        const u = y0 + ((y1 - y0) * i) / 4;
        const y = log ? Math.pow(10, u) : u;
        children.push(svg('line', { x1: m.l, x2: W - m.r, y1: py(y), y2: py(y), class: 'grid' }));
        children.push(svg('text', { x: m.l - 6, y: py(y) + 4, 'text-anchor': 'end', class: 'tick' }, tick(y)));
      }
      if (log) children.push(svg('text', { x: m.l + 4, y: m.t + 10, class: 'tick' }, 'log scale'));
      for (let i = 0; i <= 4; i++) {
        const x = x0 + ((x1 - x0) * i) / 4;
        children.push(svg('text', { x: px(x), y: H - m.b + 18, 'text-anchor': 'middle', class: 'tick' }, opts.xfmt(x)));
      }
      if (opts.xlabel) {
        children.push(svg('text', { x: (m.l + W - m.r) / 2, y: H - 5, 'text-anchor': 'middle', class: 'axis-label', 'data-axis': 'x' }, opts.xlabel));
      }
      if (opts.ylabel) {
        const yc = (m.t + H - m.b) / 2;
        children.push(svg('text', { x: 12, y: yc, 'text-anchor': 'middle', transform: 'rotate(-90 12 ' + yc + ')', class: 'axis-label', 'data-axis': 'y' }, opts.ylabel));
      }
      children.push(svg('line', { x1: m.l, x2: m.l, y1: m.t, y2: H - m.b, class: 'axis' }));
      children.push(svg('line', { x1: m.l, x2: W - m.r, y1: H - m.b, y2: H - m.b, class: 'axis' }));
    }
    lines.forEach((line, n) => {
      const legend = svg('text', { x: W - m.r - 4, y: m.t + 12 + 13 * n, 'text-anchor': 'end', class: 'legend', fill: line.colour }, line.label);
      if (line.dots) {
        const g = svg('g', Object.assign({ class: 'dots', fill: line.colour }, line.attrs || {}));
        for (let k = 0; k < line.x.length; k++) {
          const y = line.y[k];
          if (y === null || !Number.isFinite(y) || !Number.isFinite(line.x[k])) continue;
          g.appendChild(svg('circle', { cx: px(line.x[k]).toFixed(1), cy: py(y).toFixed(1), r: 2.5 }));
        }
        children.push(g, legend);
        return;
      }
      let d = '';
      let pen = false;
      for (let k = 0; k < line.x.length; k++) {
        const y = line.y[k];
        if (y === null || !Number.isFinite(y)) {
          pen = false;
          continue;
        }
        d += (pen ? 'L' : 'M') + px(line.x[k]).toFixed(1) + ' ' + py(y).toFixed(1);
        pen = true;
      }
      const attrs = Object.assign({ d: d || 'M0 0', class: 'series', stroke: line.colour }, line.attrs || {});
      children.push(svg('path', attrs), legend);
    });
    el.replaceChildren(...children);
  }

  function islandChart(id, run, figure) {
    const islands = Array.from(run.history.keys()).sort((a, b) => a - b);
    const lines = islands.map((island, n) => {
      const s = run.history.get(island);
      return {
        label: 'island ' + island,
        x: s.g,
        y: s[figure],
        colour: COLOURS[n % COLOURS.length],
        attrs: {
          'data-island': island,
          'data-count': s.g.length,
          'data-first': s.g.length ? s.g[0] : '',
          'data-last': s.g.length ? s.g[s.g.length - 1] : '',
        },
      };
    });
    chart(id, lines, { xfmt: (x) => String(Math.round(x)), log: figure !== 'diversity' });
  }

  // ---- a run of several objectives: no best design, its front instead ----

  function drawPareto(run) {
    const s = run.summary;
    const names = s.objectives;
    const p = run.pareto;
    const byGeneration = { xfmt: (x) => String(Math.round(x)), xlabel: 'generation' };
    chart('chart-hypervolume', [
      { label: 'hypervolume', x: p.g, y: p.hypervolume, colour: COLOURS[0], attrs: { 'data-count': p.g.length, 'data-series': 'hypervolume' } },
    ], byGeneration);
    chart('chart-front-size', [
      { label: 'designs in the front', x: p.g, y: p.front, colour: COLOURS[2], attrs: { 'data-count': p.g.length, 'data-series': 'front' } },
    ], byGeneration);
    // The first two objectives, each minimised.
    const points = s.front_points;
    chart('chart-front', [{
      label: points.length + ' designs',
      x: points.map((q) => q[0]),
      y: points.map((q) => q[1]),
      colour: COLOURS[1],
      dots: true,
      attrs: { 'data-count': points.length },
    }], { xfmt: tick, xlabel: names[0], ylabel: names[1] || '' });
    let caption = 'the front: ' + (names[1] || '') + ' against ' + names[0];
    if (names.length > 2) caption += ' (the first two of ' + names.length + ' objectives)';
    if (s.front !== null && points.length < s.front) {
      caption += '; ' + points.length + ' of its ' + count(s.front) + ' designs, evenly along ' + names[0];
    }
    setText('front-caption', caption);
  }

  // ---- the driveline time history, computed by the dashboard on demand ----

  function maybeFetchTrace(s) {
    const genes = JSON.stringify(s.best_genes.map((g) => g.value));
    if (trace.busy || (trace.run === s.id && trace.genes === genes)) return;
    // While the best keeps changing, at most one simulation every few seconds.
    if (trace.run === s.id && Date.now() - trace.last < 3000 && s.state === 'running') return;
    trace.busy = true;
    trace.last = Date.now();
    const run = s.id;
    fetch('/api/runs/' + encodeURIComponent(run) + '/time-history')
      .then((r) => r.json().then((body) => ({ ok: r.ok, body })))
      .then(({ ok, body }) => {
        trace.busy = false;
        trace.run = run;
        trace.genes = genes;
        if (selectedId() !== run) return;
        if (!ok) {
          setText('trace-note', body.error || 'no time history');
          return;
        }
        drawTrace(body, s.problem);
      })
      .catch((e) => {
        trace.busy = false;
        setText('trace-note', 'the time history could not be fetched: ' + e);
      });
  }

  function drawTrace(t, problem) {
    setText('trace-title', t.node + ' ' + t.quantity + ' (' + t.unit + '): best design so far against the original');
    chart('chart-trace', [
      { label: 'original', x: t.original.t, y: t.original.v, colour: '#5f6b7a', attrs: { 'data-series': 'original' } },
      { label: 'best design', x: t.optimised.t, y: t.optimised.v, colour: '#cf222e', attrs: { 'data-series': 'optimised' } },
    ], { xfmt: (x) => x.toFixed(2) + ' s' });
    setText('trace-note', 'simulated by the dashboard from the run\u2019s spec; time in s');
    // The run's own objective, when it is one of them (not a weighted sum).
    const name = problem.replace(/^driveline: /, '');
    const own = t.objectives[name];
    let text = '';
    if (own) {
      const change = own.reduction_percent === null ? null : -own.reduction_percent;
      const signed = change === null ? '\u2014' : (change > 0 ? '+' : '\u2212') + Math.abs(change).toFixed(1) + ' %';
      text = name + ': ' + fmt(own.original) + ' \u2192 ' + fmt(own.optimised) + ' (' + signed + ')';
    }
    setText('objective', text);
    fill('objectives', Object.entries(t.objectives).map(([name, c]) =>
      row([cell(name), cell(fmt(c.original), 'num'), cell(fmt(c.optimised), 'num'), cell(c.reduction_percent === null ? '\u2014' : c.reduction_percent.toFixed(1) + ' %', 'num')])));
  }

  // ---- drawing ----

  function render() {
    const c = $('connection');
    if (connection) {
      c.textContent = connection.connected ? 'bus: connected' : 'bus: ' + connection.detail;
      c.title = connection.detail;
      c.className = 'badge ' + (connection.connected ? 'ok' : 'bad');
    }
    const l = $('live');
    l.textContent = live ? 'live' : 'not live: reconnecting to the dashboard';
    l.className = 'badge ' + (live ? 'ok' : 'bad');

    const ign = $('ignored');
    const bad = ignored ? ignored.malformed + ignored.oversized : 0;
    ign.hidden = bad === 0;
    ign.textContent = bad === 0 ? '' : 'Ignored bus messages: ' + ignored.malformed + ' malformed, ' + ignored.oversized + ' oversized (last: ' + (ignored.last || '') + ')';
    ign.setAttribute('data-malformed', ignored ? ignored.malformed : 0);
    ign.setAttribute('data-oversized', ignored ? ignored.oversized : 0);

    const current = selectedId();
    const list = Array.from(runs.values()).map((r) => r.summary).sort((a, b) => (a.id < b.id ? -1 : 1));
    $('no-runs').hidden = list.length > 0;
    fill('runs', list.map((s) => {
      const link = document.createElement('a');
      link.href = '#run=' + encodeURIComponent(s.id);
      link.textContent = s.id;
      const first = document.createElement('td');
      first.appendChild(link);
      const tr = row([
        first,
        cell(s.problem),
        cell(time(s.started_unix_s)),
        cell(s.generation === null ? '\u2014' : s.generation + (s.generations ? ' / ' + s.generations : ''), 'num generation'),
        cell(s.state, 'state'),
        cell(s.stop_reason || '', 'stop-reason'),
        cell(s.objectives.length ? 'hypervolume ' + fmt(s.hypervolume) : fmt(s.best_fitness), 'num best'),
      ], { 'data-run': s.id });
      if (s.id === current) tr.className = 'selected';
      tr.addEventListener('click', () => { window.location.hash = '#run=' + encodeURIComponent(s.id); });
      return tr;
    }));

    const section = $('run');
    section.hidden = current === null;
    if (current === null) return;
    const run = runs.get(current);
    const s = run.summary;
    setText('run-id', s.id);
    const st = $('run-state');
    st.textContent = s.state;
    st.className = 'badge ' + s.state;
    setText('run-problem', s.problem);
    setText('generation', s.generation === null ? '\u2014' : String(s.generation));
    setText('generations', s.generations ? 'of ' + s.generations + ' (0 to ' + (s.generations - 1) + ')' : '');
    // A run of several objectives shows its front, hypervolume and objectives instead of a best
    // design (it has none), and no time history of one.
    const multi = s.objectives.length > 0;
    for (const id of ['card-best', 'figure-best', 'figure-mean', 'genes-section']) $(id).hidden = multi;
    for (const id of ['card-front', 'card-hypervolume', 'figure-front', 'figure-hypervolume', 'figure-front-size']) $(id).hidden = !multi;
    const front = $('front-size');
    front.textContent = count(s.front);
    front.setAttribute('data-value', s.front === null ? '' : String(s.front));
    setText('objective-names', s.objectives.join(', '));
    const hv = $('hypervolume');
    hv.textContent = fmt(s.hypervolume);
    hv.setAttribute('data-value', s.hypervolume === null ? '' : String(s.hypervolume));
    const best = $('best-fitness');
    best.textContent = fmt(s.best_fitness);
    best.setAttribute('data-value', s.best_fitness === null ? '' : String(s.best_fitness));
    setText('best-island', s.best_island === null ? '' : 'on island ' + s.best_island);
    setText('evaluations', count(s.evaluations));
    setText('cache-hits', count(s.cache_hits) + ' cache hits, ' + count(s.failures) + ' failed');
    setText('eta', s.state === 'running' ? duration(s.eta_s) : '\u2014');
    setText('rate', fmt(s.rate) + ' results/s');
    setText('evaluator-count', String(s.evaluators));
    const threads = s.roster.filter((e) => e.live).reduce((n, e) => n + e.threads, 0);
    setText('threads', threads + ' threads');
    setText('stop-reason', s.stop_reason || '\u2014');
    setText('started', 'started ' + time(s.started_unix_s));
    const err = $('run-error');
    err.hidden = !s.error;
    err.textContent = s.error ? 'error: ' + s.error : '';
    const tr = $('truncated');
    tr.hidden = !s.truncated;
    tr.textContent = s.truncated ? 'History truncated at ' + count(s.points) + ' points: later generations are not drawn.' : '';

    if (multi) {
      drawPareto(run);
    } else {
      islandChart('chart-best', run, 'best');
      islandChart('chart-mean', run, 'mean');
    }
    islandChart('chart-diversity', run, 'diversity');

    fill('genes', s.best_genes.map((g) => row([cell(g.name), cell(fmt(g.value), 'num'), cell(g.unit)], { 'data-gene': g.name })));
    fill('islands', s.islands.map((i) => row([
      cell(String(i.island), 'num'), cell(fmt(i.best), 'num'), cell(fmt(i.mean), 'num'), cell(fmt(i.diversity), 'num'),
      cell(count(i.evaluations), 'num'), cell(count(i.cache_hits), 'num'),
    ], { 'data-island': i.island })));
    fill('evaluators', s.roster.map((e) => row([
      cell(e.id + (e.local ? ' (coordinator)' : '')), cell(e.host || '\u2014', 'host'), cell(String(e.threads), 'num'),
      cell(e.live ? fmt(e.items_per_s) : 'left', 'num'), cell(count(e.results), 'num'), cell(count(e.refused), 'num refused'),
      cell(duration(e.last_seen_s) + ' ago'),
    ], { 'data-evaluator': e.id, 'data-live': e.live })));
    const k = s.counters;
    fill('counters', [row([
      cell(count(k.reissued_expired), 'num'), cell(count(k.reissued_lost), 'num'), cell(count(k.late_copies), 'num'),
      cell(count(k.refused), 'num'), cell(count(k.failed_fitness), 'num'), cell(count(k.verified), 'num'),
    ])]);
    const caught = $('untrusted');
    caught.hidden = s.untrusted.length === 0;
    caught.textContent = s.untrusted.length === 0 ? '' : 'Caught returning a wrong fitness (their results computed again): ' + s.untrusted.join(', ');
    $('processes-section').hidden = s.processes.length < 2;
    fill('processes', s.processes.map((p) => row([
      cell(p.id), cell(p.hosted_islands.join(', ')), cell(p.generation === null ? '\u2014' : String(p.generation), 'num'),
      cell(p.state || 'waiting'), cell(p.alive ? 'up' : 'gone'),
    ], { 'data-process': p.id })));

    $('trace-section').hidden = !s.driveline || multi;
    if (s.driveline && !multi && s.best_genes.length) maybeFetchTrace(s);
  }

  // ---- wiring ----

  if (window.DLGA_STATE) apply(window.DLGA_STATE);
  render();
  window.addEventListener('hashchange', render);
  const events = new EventSource('/api/events');
  events.addEventListener('open', () => { live = true; render(); });
  events.addEventListener('error', () => { live = false; render(); });
  events.addEventListener('update', (e) => {
    live = true;
    apply(JSON.parse(e.data));
    render();
  });
})();
