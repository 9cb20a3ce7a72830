// Counts the pixels of a PNG that differ from a background colour, decoding
// the PNG with zlib and the format's own filters (RFC 2083), so the check
// does not trust the page that drew the image.
import { inflateSync } from 'node:zlib';

function paeth(a, b, c) {
  const p = a + b - c;
  const pa = Math.abs(p - a);
  const pb = Math.abs(p - b);
  const pc = Math.abs(p - c);
  return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
}

export function decodePng(buffer) {
  if (buffer.readUInt32BE(0) !== 0x89504e47) throw new Error('not a PNG');
  let at = 8;
  let width = 0;
  let height = 0;
  let channels = 0;
  const data = [];
  while (at < buffer.length) {
    const length = buffer.readUInt32BE(at);
    const type = buffer.toString('ascii', at + 4, at + 8);
    const body = buffer.subarray(at + 8, at + 8 + length);
    if (type === 'IHDR') {
      width = body.readUInt32BE(0);
      height = body.readUInt32BE(4);
      if (body[8] !== 8 || body[12] !== 0) throw new Error('only 8-bit, non-interlaced PNGs');
      channels = { 2: 3, 6: 4 }[body[9]];
      if (!channels) throw new Error(`PNG colour type ${body[9]} not handled`);
    } else if (type === 'IDAT') data.push(body);
    at += 12 + length;
  }
  const raw = inflateSync(Buffer.concat(data));
  const stride = width * channels;
  const pixels = Buffer.alloc(stride * height);
  for (let y = 0; y < height; y++) {
    const filter = raw[y * (stride + 1)];
    const line = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; x++) {
      const left = x >= channels ? pixels[y * stride + x - channels] : 0;
      const up = y > 0 ? pixels[(y - 1) * stride + x] : 0;
      const upLeft = x >= channels && y > 0 ? pixels[(y - 1) * stride + x - channels] : 0;
      const predictor = [0, left, up, (left + up) >> 1, paeth(left, up, upLeft)][filter];
      pixels[y * stride + x] = (line[x] + predictor) & 0xff;
    }
  }
  return { width, height, channels, pixels };
}

// Pixels whose largest channel difference from `background` exceeds `tolerance`.
export function countForeground(png, background, tolerance = 40) {
  const { width, height, channels, pixels } = png;
  let count = 0;
  for (let i = 0; i < width * height; i++) {
    const o = i * channels;
    const d = Math.max(Math.abs(pixels[o] - background[0]), Math.abs(pixels[o + 1] - background[1]),
      Math.abs(pixels[o + 2] - background[2]));
    if (d > tolerance) ++count;
  }
  return count;
}

// Pixel coordinates [x, y] of every foreground pixel (see countForeground).
export function foregroundPixels(png, background, tolerance = 40) {
  const { width, height, channels, pixels } = png;
  const out = [];
  for (let i = 0; i < width * height; i++) {
    const o = i * channels;
    const d = Math.max(Math.abs(pixels[o] - background[0]), Math.abs(pixels[o + 1] - background[1]),
      Math.abs(pixels[o + 2] - background[2]));
    if (d > tolerance) out.push([i % width, Math.floor(i / width)]);
  }
  return out;
}
