// Decodes map tiles (bare Draco point clouds, core/tiles/tile_codec) off the
// main thread with the Draco decoder three.js ships. Every attribute the tile
// carries comes back: positions (relative to the tile origin), RGB, and the
// generic intensity, label and session attributes, found by their "name"
// metadata entries.
/* global DracoDecoderModule */
importScripts('draco/draco_wasm_wrapper.js');

const ready = fetch('draco/draco_decoder.wasm')
  .then((r) => r.arrayBuffer())
  .then((wasmBinary) => DracoDecoderModule({ wasmBinary }));

function readAttribute(draco, decoder, pc, id, Type, dracoType) {
  const attribute = decoder.GetAttribute(pc, id);
  const values = pc.num_points() * attribute.num_components();
  const bytes = values * Type.BYTES_PER_ELEMENT;
  const ptr = draco._malloc(bytes);
  decoder.GetAttributeDataArrayForAllPoints(pc, attribute, dracoType, bytes, ptr);
  const heap = Type === Float32Array ? draco.HEAPF32 : Type === Uint16Array ? draco.HEAPU16 : draco.HEAPU8;
  const out = new Type(heap.buffer, ptr, values).slice();
  draco._free(ptr);
  return { data: out, dataType: attribute.data_type() };
}

function decode(draco, buffer) {
  const decoder = new draco.Decoder();
  const pc = new draco.PointCloud();
  try {
    const array = new Int8Array(buffer);
    const status = decoder.DecodeArrayToPointCloud(array, array.byteLength, pc);
    if (!status.ok()) throw new Error(`not a Draco point cloud: ${status.error_msg()}`);
    const n = pc.num_points();
    const result = { count: n };
    const position = decoder.GetAttributeId(pc, draco.POSITION);
    result.position = readAttribute(draco, decoder, pc, position, Float32Array, draco.DT_FLOAT32).data;
    const color = decoder.GetAttributeId(pc, draco.COLOR);
    if (color >= 0) {
      const wide = decoder.GetAttribute(pc, color).data_type() === draco.DT_UINT16;
      const rgb = readAttribute(draco, decoder, pc, color, wide ? Uint16Array : Uint8Array,
        wide ? draco.DT_UINT16 : draco.DT_UINT8).data;
      result.color = wide ? Uint8Array.from(rgb, (v) => v >> 8) : rgb;
    }
    for (const name of ['intensity', 'label', 'session']) {
      const id = decoder.GetAttributeIdByMetadataEntry(pc, 'name', name);
      if (id >= 0) result[name] = readAttribute(draco, decoder, pc, id, Float32Array, draco.DT_FLOAT32).data;
    }
    return result;
  } finally {
    draco.destroy(pc);
    draco.destroy(decoder);
  }
}

self.onmessage = async ({ data: { id, buffer } }) => {
  try {
    const draco = await ready;
    const tile = decode(draco, buffer);
    const transfer = [tile.position.buffer];
    for (const k of ['color', 'intensity', 'label', 'session']) if (tile[k]) transfer.push(tile[k].buffer);
    self.postMessage({ id, tile }, transfer);
  } catch (error) {
    self.postMessage({ id, error: String(error && error.message ? error.message : error) });
  }
};
