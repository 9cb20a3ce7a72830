// Trajectories (one line per session, keyframe positions in order) and
// loop closures (a segment between the two keyframes a loop joins).
import * as THREE from 'three';

export function sessionColour(id) {  // the shader's palette, on the CPU
  const h = (id * 0.61803 + 0.1) % 1;
  return new THREE.Color().setHSL(h, 1.0, 0.8);
}

function disposeChildren(group) {
  for (const child of [...group.children]) {
    child.geometry.dispose();
    child.material.dispose();
    group.remove(child);
  }
}

export class Overlays {
  constructor(scene) {
    this.trajectories = new THREE.Group();
    this.loops = new THREE.Group();
    this.trajectories.renderOrder = this.loops.renderOrder = 1;
    scene.add(this.trajectories, this.loops);
    this.sessionCount = 0;
    this.loopCount = 0;
  }

  update(data) {
    disposeChildren(this.trajectories);
    disposeChildren(this.loops);
    this.sessionCount = 0;
    for (const session of data.sessions) {
      if (session.positions.length < 2) continue;
      const geometry = new THREE.BufferGeometry().setFromPoints(
        session.positions.map(([x, y, z]) => new THREE.Vector3(x, y, z)));
      const material = new THREE.LineBasicMaterial({ color: sessionColour(session.id), depthTest: false });
      this.trajectories.add(new THREE.Line(geometry, material));
      ++this.sessionCount;
    }
    const ends = [];
    for (const loop of data.loops) ends.push(new THREE.Vector3(...loop.from), new THREE.Vector3(...loop.to));
    this.loopCount = data.loops.length;
    if (ends.length) {
      const geometry = new THREE.BufferGeometry().setFromPoints(ends);
      const material = new THREE.LineBasicMaterial({ color: 0xff9f1c, depthTest: false });
      this.loops.add(new THREE.LineSegments(geometry, material));
    }
  }
}
