// phongkit live report: relight the comparison and re-tune its ambient in the browser.
//
// Every image of a comparison is linear in the light scales s_k and the ambient Ia
// (docs/design.md 3.3):
//   global(s)    = emission_g + sum_k s_k (direct_k + indirect_k)
//   local(s, Ia) = emission_l + ka Ia + sum_k s_k local_k      (shadowed_k with shadows on)
// The page embeds those layers per light as the terms they make (direct, indirect, the
// model residual local_shadowed - direct and the shadow leak local - local_shadowed), so
// that every difference it measures is a layer, not two half floats that cancel (half
// floats, gzip, base64: see phongkit/report/live.py,
// whose LiveModel.evaluate is the reference this script is tested against). This script
// decodes them once, then recomposes every image, term, number and chart of the live
// panel on each change of a control. No network, no framework.
(() => {
  "use strict";

  const root = document.getElementById("live");
  if (!root) return;

  const SRGB_TABLE_SIZE = 4096;   // linear [0, 1] -> 8-bit sRGB, one entry per step
  const MAP_ENTRIES = 256;        // colour maps: matplotlib's 256 entries
  const THUMBNAIL_SIDE = 128;     // the ladder's small pictures are drawn at most this big
  const SAME_SCALE_TOLERANCE = 1e-12;
  const PERCENT_DIGITS = 2;
  const SIGNIFICANT_DIGITS = 4;
  const STALE_GREY = 200;
  const RGB = ["R", "G", "B"];

  // ================================================================ decoding

  function base64Bytes(text) {
    if (Uint8Array.fromBase64) return Uint8Array.fromBase64(text);
    const binary = atob(text);
    const bytes = new Uint8Array(binary.length);
    for (let i = 0; i < binary.length; i++) bytes[i] = binary.charCodeAt(i);
    return bytes;
  }

  async function gunzip(bytes) {
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Uint8Array(await new Response(stream).arrayBuffer());
  }

  // Every IEEE half float (by its 16 bits) as a float32.
  function halfFloatTable() {
    const table = new Float32Array(65536);
    for (let bits = 0; bits < 65536; bits++) {
      const sign = bits & 0x8000 ? -1 : 1;
      const exponent = (bits >> 10) & 0x1f;
      const mantissa = bits & 0x3ff;
      if (exponent === 0) table[bits] = sign * mantissa * 2 ** -24;
      else if (exponent === 31) table[bits] = mantissa ? NaN : sign * Infinity;
      else table[bits] = sign * (1 + mantissa / 1024) * 2 ** (exponent - 15);
    }
    return table;
  }

  // name -> Float32Array (pixels * channels); each layer is its low bytes, then its high bytes.
  async function decodeLayers(meta, text) {
    const bytes = await gunzip(base64Bytes(text));
    const half = halfFloatTable();
    const pixels = meta.width * meta.height;
    const layers = Object.create(null);  // keyed by names made of emitter ids
    for (const layer of meta.layers) {
      const n = pixels * layer.channels;
      const values = new Float32Array(n);
      if (!layer.zero) {
        const low = bytes.subarray(layer.offset, layer.offset + n);
        const high = bytes.subarray(layer.offset + n, layer.offset + 2 * n);
        for (let i = 0; i < n; i++) values[i] = half[low[i] | (high[i] << 8)];
      }
      layers[layer.name] = values;
    }
    return layers;
  }

  // ================================================================ numbers (phongkit/metrics.py)

  function luminanceSum(rgb, weights) {
    const [wr, wg, wb] = weights;
    let sum = 0;
    for (let i = 0; i < rgb.length; i += 3) sum += wr * rgb[i] + wg * rgb[i + 1] + wb * rgb[i + 2];
    return sum;
  }

  // relMSE and MAE of x against the reference r, and the luminance x lacks, in one pass.
  function measure(x, r, meta, referenceLuminance) {
    const eps = meta.relmseEps, [wr, wg, wb] = meta.luminance;
    let squared = 0, absolute = 0, luminance = 0;
    for (let i = 0; i < x.length; i += 3) {
      const dr = x[i] - r[i], dg = x[i + 1] - r[i + 1], db = x[i + 2] - r[i + 2];
      squared += dr * dr / (r[i] * r[i] + eps) + dg * dg / (r[i + 1] * r[i + 1] + eps)
        + db * db / (r[i + 2] * r[i + 2] + eps);
      absolute += Math.abs(dr) + Math.abs(dg) + Math.abs(db);
      luminance += wr * x[i] + wg * x[i + 1] + wb * x[i + 2];
    }
    return { relmse: squared / x.length, mae: absolute / x.length,
             missing_fraction: missingFraction(luminance, referenceLuminance) };
  }

  // (sum Y(reference) - sum Y(x)) / sum Y(reference); undefined (null) for a black reference.
  function missingFraction(luminance, referenceLuminance) {
    return referenceLuminance > 0 ? 1 - luminance / referenceLuminance : null;
  }

  // Least squares of base + weight * Ia against target, per channel, clamped to >= 0
  // (phongkit/decompose.py best_ambient).
  function fitAmbient(base, weight, target) {
    const numerator = [0, 0, 0], denominator = [0, 0, 0];
    for (let i = 0; i < base.length; i += 3) {
      for (let c = 0; c < 3; c++) {
        numerator[c] += weight[i + c] * (target[i + c] - base[i + c]);
        denominator[c] += weight[i + c] * weight[i + c];
      }
    }
    return numerator.map((n, c) => (denominator[c] > 0 ? Math.max(n / denominator[c], 0) : 0));
  }

  // out = base + weight * Ia (per channel)
  function addWeighted(out, base, weight, Ia) {
    for (let i = 0; i < base.length; i += 3) {
      for (let c = 0; c < 3; c++) out[i + c] = base[i + c] + weight[i + c] * Ia[c];
    }
    return out;
  }

  // ================================================================ the model

  function buildModel(meta, layers) {
    const pixels = meta.width * meta.height, size = 3 * pixels;
    const perLight = (prefix) => meta.keys.map((key) => layers[`${prefix}.${key}`]);
    const image = () => new Float32Array(size);
    const model = {
      meta, pixels, size, ka: layers.ka, ao: layers.ao,
      localEmission: layers["local.emission"], globalEmission: layers["global.emission"],
      direct: perLight("direct"), indirect: perLight("indirect"),
      residual: perLight("model"), leak: perLight("leak"),
      // the layers the rung recipes add (meta.ladder[].page.add): ka, ka AO (of Ia in the
      // best fit with occlusion, phongkit/ladder.py), the weight of Ia in the
      // ambient-occlusion rung, and beyond.ID: what a path rung leaves out of global
      layers: { ka: layers.ka, ka_ao: image(), occlusion_weight: layers.occlusion_weight },
      // the images of the current settings, overwritten by every update
      images: {}, rungs: {},
    };
    for (const name in layers) if (name.startsWith("beyond.")) model.layers[name] = layers[name];
    const kaAo = model.layers.ka_ao;
    for (let i = 0; i < size; i++) kaAo[i] = model.ka[i] * model.ao[(i / 3) | 0];
    for (const name of ["local", "global", "localBase", "unshadowed", "shadowed", "direct",
                        "ambient", "shadow", "interreflection", "model", "error"]) {
      model.images[name] = image();
    }
    for (const row of meta.ladder) if (row.page && row.page.add) model.rungs[row.id] = image();
    // luminance of each per-light layer: the per-light shares are these times s_k
    const weights = meta.luminance;
    model.luminance = {
      globalEmission: luminanceSum(model.globalEmission, weights),
      direct: model.direct.map((layer) => luminanceSum(layer, weights)),
      indirect: model.indirect.map((layer) => luminanceSum(layer, weights)),
      leak: model.leak.map((layer) => luminanceSum(layer, weights)),
    };
    return model;
  }

  // The common scale of every light, or null when they differ (1 without lights).
  function uniformScale(scales) {
    if (!scales.length) return 1;
    return scales.every((s) => Math.abs(s - scales[0]) <= SAME_SCALE_TOLERANCE) ? scales[0] : null;
  }

  // One pass over the pixels: the images and terms of the current settings.
  function compose(model, settings, scales) {
    const { ka, localEmission, globalEmission, images } = model;
    const { local, global, localBase, shadowed, direct, ambient, shadow, interreflection,
            error } = images;
    const modelTerm = images.model, unshadowed = images.unshadowed;
    const lights = scales.length, Ia = settings.ambient, shadows = settings.shadows;
    const directLayers = model.direct, indirectLayers = model.indirect;
    const residualLayers = model.residual, leakLayers = model.leak;
    for (let i = 0, c = 0; i < model.size; i++) {
      let lightDirect = 0, lightIndirect = 0, residual = 0, leak = 0;
      for (let k = 0; k < lights; k++) {
        const s = scales[k];
        lightDirect += s * directLayers[k][i];
        lightIndirect += s * indirectLayers[k][i];
        residual += s * residualLayers[k][i];
        leak += s * leakLayers[k][i];
      }
      const A = ka[i] * Ia[c];
      const shadowedImage = localEmission[i] + lightDirect + residual;
      const unshadowedImage = shadowedImage + leak;
      const directImage = globalEmission[i] + lightDirect;
      const globalImage = directImage + lightIndirect;
      const base = shadows ? shadowedImage : unshadowedImage;
      const S = shadows ? 0 : leak;                        // S = (local - A) - shadowed
      const M = localEmission[i] - globalEmission[i] + residual;  // M = shadowed - direct
      local[i] = base + A;
      localBase[i] = base;                                 // what the ambient fit adds ka Ia to
      global[i] = globalImage;
      shadowed[i] = shadowedImage;
      direct[i] = directImage;
      ambient[i] = A;                                      // A = ka Ia
      shadow[i] = S;
      interreflection[i] = lightIndirect;                  // R = global - direct
      modelTerm[i] = M;
      error[i] = S + A - lightIndirect + M;                // E = local - global = S + A - R + M
      unshadowed[i] = unshadowedImage;
      if (++c === 3) c = 0;
    }
    return images;
  }

  // The ladder's rung images from their recipes (phongkit/ladder.py RUNGS, embedded as
  // meta.ladder[].page): base, or base + add * times; null where a rung cannot follow.
  function rungImages(model, images, settings, uniform) {
    const result = {};
    for (const row of model.meta.ladder) {
      const recipe = row.page;
      if (!recipe || row.lights === "fixed" || (row.lights === "uniform" && uniform === null)) {
        result[row.id] = null;
        continue;
      }
      const base = images[recipe.base];
      if (!recipe.add) {
        result[row.id] = base;
        continue;
      }
      const layer = model.layers[recipe.add === "beyond" ? `beyond.${row.id}` : recipe.add];
      const coefficient = recipe.times === "ambient" ? settings.ambient
        : recipe.times === "fit" ? fitAmbient(base, layer, images.global)
        : [-uniform, -uniform, -uniform];  // "-uniform": global - u * beyond
      result[row.id] = addWeighted(model.rungs[row.id], base, layer, coefficient);
    }
    return result;
  }

  // Everything the panel shows, at the current settings.
  function evaluate(model, settings) {
    const meta = model.meta, weights = meta.luminance;
    const scales = meta.keys.map((key) => settings.scales.get(key));
    const uniform = uniformScale(scales);
    const images = compose(model, settings, scales);
    const total = luminanceSum(images.global, weights);
    const fraction = (value) => (total > 0 ? value / total : null);
    const share = (rgb) => fraction(luminanceSum(rgb, weights));
    const localError = measure(images.local, images.global, meta, total);
    const numbers = {
      relmse: localError.relmse,
      mae: localError.mae,
      indirect_fraction: share(images.interreflection),
      shadow_leak_fraction: share(images.shadow),
      ambient_fraction: share(images.ambient),
      model_fraction: share(images.model),
    };
    const best = fitAmbient(images.localBase, model.ka, images.global);

    const rungs = rungImages(model, images, settings, uniform);
    const ladder = meta.ladder.map((row) => {
      const image = rungs[row.id];
      const follows = Boolean(image);
      let values = row.rendered;
      if (image === images.global) {
        values = { relmse: 0, mae: 0, missing_fraction: missingFraction(total, total) };
      } else if (follows) {
        values = measure(image, images.global, meta, total);
      }
      return { ...row, image, follows, values };
    });

    const perLight = meta.keys.map((key, k) => ({
      key,
      direct: fraction(scales[k] * model.luminance.direct[k]),
      indirect: fraction(scales[k] * model.luminance.indirect[k]),
      shadow_leak: settings.shadows ? 0 : fraction(scales[k] * model.luminance.leak[k]),
    }));
    const lightDirect = scales.reduce((sum, s, k) => sum + s * model.luminance.direct[k], 0);
    return { images, numbers, best, ladder, perLight, uniform,
             paths: pathShares(model, uniform, fraction, lightDirect) };
  }

  // Per bounce and per lobe, as [share, follows]: emission and bounce 1 always follow;
  // the channels without a per-light split only with one common light scale (else the
  // page shows their rendered values).
  function pathShares(model, uniform, fraction, lightDirect) {
    const meta = model.meta, sums = meta.pathLuminance;
    const scaled = (name) => (uniform === null ? [null, false] : [fraction(uniform * sums[name]), true]);
    const perBounce = [[fraction(lightDirect), true]];
    for (let k = 2; k <= meta.bounces; k++) perBounce.push(scaled(`bounce.${k}`));
    const perLobe = {};
    for (const kind of ["direct", "indirect"]) {
      perLobe[kind] = {};
      for (const lobe of meta.lobes) perLobe[kind][lobe] = scaled(`${kind}.${lobe}`);
    }
    return { emission: [fraction(model.luminance.globalEmission), true], perBounce, perLobe,
             whitted: scaled("whitted") };
  }

  // ================================================================ pictures

  function srgbTable() {
    const table = new Uint8ClampedArray(SRGB_TABLE_SIZE);
    for (let j = 0; j < SRGB_TABLE_SIZE; j++) {
      const v = j / (SRGB_TABLE_SIZE - 1);
      const encoded = v <= 0.0031308 ? 12.92 * v : 1.055 * v ** (1 / 2.4) - 0.055;
      table[j] = Math.round(encoded * 255);
    }
    return table;
  }

  function parseColourMap(hex) {
    const entries = new Uint8Array(MAP_ENTRIES * 3);
    for (let j = 0; j < entries.length; j++) entries[j] = parseInt(hex.substr(2 * j, 2), 16);
    return entries;
  }

  // A canvas of the data's size divided by step (nearest pixel), with its pixel buffer.
  function surface(canvas, view, step) {
    if (!canvas.picture) {
      canvas.width = Math.ceil(view.width / step);
      canvas.height = Math.ceil(view.height / step);
      canvas.context = canvas.getContext("2d");
      canvas.picture = canvas.context.createImageData(canvas.width, canvas.height);
    }
    return canvas.picture;
  }

  function drawRadiance(canvas, rgb, scale, view, step = 1) {
    const picture = surface(canvas, view, step);
    const px = picture.data, top = SRGB_TABLE_SIZE - 1, table = view.srgb, gain = scale * top;
    let o = 0;
    for (let y = 0; y < view.height; y += step) {
      for (let x = 0, i = 3 * y * view.width; x < view.width; x += step, i += 3 * step, o += 4) {
        for (let c = 0; c < 3; c++) {
          const v = rgb[i + c] * gain;
          px[o + c] = table[v <= 0 ? 0 : v >= top ? top : (v + 0.5) | 0];
        }
        px[o + 3] = 255;
      }
    }
    canvas.context.putImageData(picture, 0, 0);
  }

  // A rung that cannot follow the lights: grey, and the figure says why.
  function drawStale(canvas, view, step) {
    const picture = surface(canvas, view, step);
    picture.data.fill(STALE_GREY);
    for (let o = 3; o < picture.data.length; o += 4) picture.data[o] = 255;
    canvas.context.putImageData(picture, 0, 0);
  }

  function drawFalseColour(canvas, values, map, vmin, vmax, view) {
    const picture = surface(canvas, view, 1);
    const px = picture.data, span = vmax - vmin > 0 ? vmax - vmin : 1;
    for (let p = 0, o = 0; p < values.length; p++, o += 4) {
      const t = (values[p] - vmin) / span;
      const j = 3 * (t <= 0 ? 0 : t >= 1 ? MAP_ENTRIES - 1 : Math.floor(t * MAP_ENTRIES));
      px[o] = map[j]; px[o + 1] = map[j + 1]; px[o + 2] = map[j + 2]; px[o + 3] = 255;
    }
    canvas.context.putImageData(picture, 0, 0);
  }

  function luminanceMap(out, rgb, weights) {
    const [wr, wg, wb] = weights;
    for (let p = 0, i = 0; p < out.length; p++, i += 3) {
      out[p] = wr * rgb[i] + wg * rgb[i + 1] + wb * rgb[i + 2];
    }
    return out;
  }

  function meanAbsMap(out, rgb) {
    for (let p = 0, i = 0; p < out.length; p++, i += 3) {
      out[p] = (Math.abs(rgb[i]) + Math.abs(rgb[i + 1]) + Math.abs(rgb[i + 2])) / 3;
    }
    return out;
  }

  // The k-th smallest value (0-based) of values, which it reorders (quickselect).
  function select(values, k) {
    let lo = 0, hi = values.length - 1;
    while (hi > lo) {
      const pivot = values[(lo + hi) >> 1];
      let i = lo, j = hi;
      while (i <= j) {
        while (values[i] < pivot) i++;
        while (values[j] > pivot) j--;
        if (i <= j) { const t = values[i]; values[i] = values[j]; values[j] = t; i++; j--; }
      }
      if (k <= j) hi = j; else if (k >= i) lo = i; else return values[k];
    }
    return values[k];
  }

  // numpy.percentile (linear interpolation) of |values| pooled over maps, into pool.
  function absPercentile(maps, percentile, pool) {
    let n = 0;
    for (const m of maps) for (let i = 0; i < m.length; i++) pool[n++] = Math.abs(m[i]);
    if (!n) return 0;
    const values = pool.subarray(0, n);
    const rank = (percentile / 100) * (n - 1), below = Math.floor(rank);
    const low = select(values, below);
    if (below + 1 >= n) return low;
    let next = Infinity;  // the (below + 1)-th smallest: the least of the part above
    for (let i = below + 1; i < n; i++) if (values[i] < next) next = values[i];
    return low + (rank - below) * (next - low);
  }

  // As phongkit/report/images.py signed_limit and magnitude_limit: the percentile, else
  // the largest value, else 1.
  function robustLimit(maps, percentile, pool) {
    const limit = absPercentile(maps, percentile, pool);
    if (Number.isFinite(limit) && limit > 0) return limit;
    let largest = 0;
    for (const m of maps) for (let i = 0; i < m.length; i++) largest = Math.max(largest, Math.abs(m[i]));
    return largest > 0 ? largest : 1;
  }

  function formatTick(value) {
    if (Math.abs(value) < 1e-12) return "0";
    return Number(value.toPrecision(3)).toString().replace("-", "\u2212");
  }

  function setColourBar(bar, vmin, vmax) {
    bar.dataset.vmin = String(vmin);
    bar.dataset.vmax = String(vmax);
    const ticks = bar.querySelectorAll(".ticks span");
    ticks.forEach((tick, j) => {
      tick.textContent = formatTick(vmin + ((vmax - vmin) * j) / (ticks.length - 1));
    });
  }

  function draw(view, state, settings) {
    const { images } = state, meta = view.meta;
    const scale = meta.exposureScale * 2 ** settings.exposureStops;
    drawRadiance(view.localCanvas, images.local, scale, view);
    drawRadiance(view.globalCanvas, images.global, scale, view);
    const step = Math.max(1, Math.ceil(Math.max(view.width, view.height) / THUMBNAIL_SIDE));
    state.ladder.forEach((rung, j) => {
      const canvas = view.rungCanvases[j];
      canvas.closest("figure").classList.toggle("stale", !rung.follows);
      if (rung.follows) drawRadiance(canvas, rung.image, scale, view, step);
      else drawStale(canvas, view, step);
    });
    // |local - global|: magnitude map from 0 to its percentile
    const difference = meanAbsMap(view.maps.difference, images.error);
    const differenceLimit = robustLimit([difference], meta.percentile, view.maps.pool);
    drawFalseColour(view.difference, difference, view.magnitudeMap, 0, differenceLimit, view);
    setColourBar(view.differenceBar, 0, differenceLimit);
    // the terms: luminance, one symmetric scale for the row
    const terms = view.termCanvases.map((canvas, j) =>
      luminanceMap(view.maps.terms[j], images[canvas.dataset.term], meta.luminance));
    const termLimit = robustLimit(terms, meta.percentile, view.maps.pool);
    view.termCanvases.forEach((canvas, j) =>
      drawFalseColour(canvas, terms[j], view.divergingMap, -termLimit, termLimit, view));
    view.termBars.forEach((bar) => setColourBar(bar, -termLimit, termLimit));
  }

  // ================================================================ numbers and charts on the page

  function formatNumber(value, format) {
    if (value === null || value === undefined || !Number.isFinite(value)) return "\u2013";
    if (format === "pct2") {
      const text = (100 * value).toFixed(PERCENT_DIGITS);
      return `${Number(text) === 0 ? text.replace("-", "") : text}\u202f%`;
    }
    if (format === "scale") return `\u00d7${value.toFixed(2)}`;
    if (format === "fix3") return value.toFixed(3);
    if (format === "stops") return `${value < 0 ? "\u2212" : "+"}${Math.abs(value).toFixed(2)} EV`;
    return Number(value.toPrecision(SIGNIFICANT_DIGITS)).toString();
  }

  // What every live number shows: name -> [value, follows]; what cannot follow the
  // current lights keeps its value at the rendered settings.
  function numbersOf(state, rendered) {
    const values = Object.create(null);  // names hold emitter ids: no inherited keys
    const put = (name, value, follows = true) => { values[name] = [value, follows]; };
    const putPath = (name, [value, follows]) => put(name, follows ? value : rendered[name], follows);
    for (const name in state.numbers) put(name, state.numbers[name]);
    state.best.forEach((v, c) => put(`best_ambient.${RGB[c]}`, v));
    putPath("emission_fraction", state.paths.emission);
    putPath("whitted_fraction", state.paths.whitted);
    state.paths.perBounce.forEach((v, j) => putPath(`per_bounce.${j + 1}`, v));
    for (const kind in state.paths.perLobe) {
      for (const lobe in state.paths.perLobe[kind]) {
        putPath(`per_lobe.${kind}.${lobe}`, state.paths.perLobe[kind][lobe]);
      }
    }
    for (const row of state.perLight) {
      for (const part of ["direct", "indirect", "shadow_leak"]) {
        put(`per_light.${row.key}.${part}`, row[part]);
      }
    }
    for (const row of state.ladder) {
      for (const part of ["relmse", "mae", "missing_fraction"]) {
        put(`ladder.${row.id}.${part}`, row.values[part], row.follows);
      }
    }
    return values;
  }

  // The values at the rendered settings of what has no per-light split.
  function renderedNumbers(meta) {
    const values = Object.assign(Object.create(null),
                                 { whitted_fraction: meta.rendered.whittedFraction });
    meta.rendered.perBounce.forEach((v, j) => { values[`per_bounce.${j + 1}`] = v; });
    for (const kind in meta.rendered.perLobe) {
      for (const lobe in meta.rendered.perLobe[kind]) {
        values[`per_lobe.${kind}.${lobe}`] = meta.rendered.perLobe[kind][lobe];
      }
    }
    return values;
  }

  function showNumbers(view, state) {
    const values = numbersOf(state, view.rendered);
    for (const element of view.numbers) {
      const entry = values[element.dataset.metric];
      if (!entry) continue;
      const [value, follows] = entry;
      element.dataset.value = value === null || value === undefined ? "null" : String(value);
      element.dataset.follows = String(follows);
      element.textContent = formatNumber(value, element.dataset.format) + (follows ? "" : "\u2020");
    }
    for (const chart of view.charts) {
      const shown = chart.bars.map((bar) => Math.abs((values[bar.dataset.bar] || [0])[0]) || 0);
      const largest = chart.unit ? 1 : Math.max(...shown, 1e-12);
      chart.bars.forEach((bar, j) => {
        bar.style.width = `${Math.min(100, (100 * shown[j]) / largest).toFixed(2)}%`;
      });
    }
  }

  // ================================================================ controls

  function readControls(view) {
    // scales by emitter id: a Map, so that ids such as "__proto__" are keys like any other
    const settings = { scales: new Map(), ambient: [0, 0, 0], shadows: false, exposureStops: 0 };
    for (const input of view.controls) {
      const param = input.dataset.param;
      if (param.startsWith("light.")) settings.scales.set(param.slice("light.".length), Number(input.value));
      else if (param.startsWith("ambient.")) settings.ambient[RGB.indexOf(param.slice(-1))] = Number(input.value);
      else if (param === "shadows") settings.shadows = input.checked;
      else if (param === "exposure") settings.exposureStops = Number(input.value);
    }
    return settings;
  }

  function control(view, param) {
    return view.controls.find((input) => input.dataset.param === param);
  }

  function setSlider(input, value) {
    if (value > Number(input.max)) input.max = String(value);
    input.value = String(value);
  }

  function setAmbient(view, rgb) {
    RGB.forEach((channel, c) => setSlider(control(view, `ambient.${channel}`), rgb[c]));
    setSlider(control(view, "ambient"), (rgb[0] + rgb[1] + rgb[2]) / 3);
  }

  function showControlValues(view) {
    for (const output of view.outputs) {
      const input = control(view, output.dataset.show);
      output.textContent = formatNumber(Number(input.value), output.dataset.format);
    }
  }

  function reset(view) {
    for (const input of view.controls) {
      if (input.type === "checkbox") input.checked = input.defaultChecked;
      else input.value = input.defaultValue;
    }
    setAmbient(view, view.meta.renderedAmbient);
  }

  // ================================================================ the panel

  // Recompute and redraw everything; the time it takes is on the panel (data-update-ms).
  function update(view) {
    const start = performance.now();
    const settings = readControls(view);
    view.state = evaluate(view.model, settings);
    draw(view, view.state, settings);
    showNumbers(view, view.state);
    showControlValues(view);
    const elapsed = performance.now() - start;
    root.dataset.updateMs = elapsed.toFixed(2);
    view.timing.textContent = `${elapsed.toFixed(0)} ms`;
    // and until the frame that shows it is painted (the task after its animation frame)
    requestAnimationFrame(() => setTimeout(() => {
      root.dataset.frameMs = (performance.now() - start).toFixed(2);
    }, 0));
  }

  function onInput(view, input) {
    const param = input.dataset.param;
    if (param === "ambient") setAmbient(view, [0, 1, 2].map(() => Number(input.value)));
    else if (param.startsWith("ambient.")) {
      const rgb = RGB.map((channel) => Number(control(view, `ambient.${channel}`).value));
      control(view, "ambient").value = String((rgb[0] + rgb[1] + rgb[2]) / 3);
    }
    update(view);
  }

  async function start() {
    const meta = JSON.parse(document.getElementById("live-meta").textContent);
    const layers = await decodeLayers(meta, document.getElementById("live-data").textContent);
    const pixels = meta.width * meta.height;
    const termCanvases = [...root.querySelectorAll("canvas[data-term]")];
    const view = {
      meta, model: buildModel(meta, layers), width: meta.width, height: meta.height,
      srgb: srgbTable(),
      magnitudeMap: parseColourMap(meta.colourMaps[meta.magnitudeMap]),
      divergingMap: parseColourMap(meta.colourMaps[meta.divergingMap]),
      controls: [...root.querySelectorAll("[data-param]")],
      outputs: [...root.querySelectorAll("output[data-show]")],
      localCanvas: root.querySelector("canvas[data-image='local']"),
      globalCanvas: root.querySelector("canvas[data-image='global']"),
      rungCanvases: meta.ladder.map((row) => root.querySelector(`canvas[data-image='rung.${row.id}']`)),
      difference: root.querySelector("canvas[data-map='difference']"),
      differenceBar: root.querySelector("[data-cbar='difference']"),
      termCanvases,
      termBars: [...root.querySelectorAll("[data-cbar='terms']")],
      maps: { difference: new Float32Array(pixels), pool: new Float32Array(termCanvases.length * pixels),
              terms: termCanvases.map(() => new Float32Array(pixels)) },
      numbers: [...root.querySelectorAll("[data-live][data-metric]")],
      charts: [...root.querySelectorAll("[data-chart]")].map((chart) => ({
        unit: chart.dataset.scale === "unit", bars: [...chart.querySelectorAll("[data-bar]")] })),
      rendered: renderedNumbers(meta),
      timing: root.querySelector("[data-show-update-ms]"),
    };
    for (const input of view.controls) input.addEventListener("input", () => onInput(view, input));
    root.querySelector("[data-action='fit-ambient']").addEventListener("click", () => {
      setAmbient(view, view.state.best);
      update(view);
    });
    root.querySelector("[data-action='reset']").addEventListener("click", () => {
      reset(view);
      update(view);
    });
    reset(view);
    update(view);
    root.hidden = false;
    root.dataset.live = "ready";  // the browser tests wait for this
  }

  start().catch((error) => {
    root.dataset.live = "failed";
    console.error("phongkit live report:", error);
  });
})();
