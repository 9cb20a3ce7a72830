// The measure tool: the distance in metres between two picked map points.
import * as THREE from 'three';

export class MeasureTool {
  constructor(scene, camera, canvas, targets, onResult) {
    this.camera = camera;
    this.canvas = canvas;
    this.targets = targets;  // () => the objects to pick from
    this.onResult = onResult;
    this.raycaster = new THREE.Raycaster();
    this.picked = [];
    this.active = false;
    this.group = new THREE.Group();
    scene.add(this.group);
  }

  setActive(active) {
    this.active = active;
    this.clear();
  }

  clear() {
    for (const child of [...this.group.children]) {
      child.geometry.dispose();
      child.material.dispose();
      this.group.remove(child);
    }
    this.picked = [];
  }

  // The map point under a canvas pixel, or null.
  pick(clientX, clientY) {
    const rect = this.canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1,
      -((clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    // Pick within a few pixels' width at the distance of the orbit target.
    const distance = this.camera.position.length() > 0 ? this.camera.userData.targetDistance || 50 : 50;
    const metresPerPixel = (2 * distance * Math.tan((this.camera.fov * Math.PI) / 360)) / rect.height;
    this.raycaster.params.Points.threshold = Math.max(0.05, 4 * metresPerPixel);
    const hits = this.raycaster.intersectObjects(this.targets(), true);
    return hits.length ? hits[0].point.clone() : null;
  }

  click(clientX, clientY) {
    if (!this.active) return false;
    const point = this.pick(clientX, clientY);
    if (!point) return true;
    if (this.picked.length === 2) this.clear();
    this.picked.push(point);
    this.marker(point);
    if (this.picked.length === 2) {
      const [a, b] = this.picked;
      const geometry = new THREE.BufferGeometry().setFromPoints([a, b]);
      this.group.add(new THREE.Line(geometry, new THREE.LineBasicMaterial({ color: 0xffffff, depthTest: false })));
      this.onResult(a.distanceTo(b), a, b);
    }
    return true;
  }

  marker(point) {
    const geometry = new THREE.BufferGeometry().setFromPoints([point]);
    const material = new THREE.PointsMaterial({ color: 0xffffff, size: 8, sizeAttenuation: false, depthTest: false });
    this.group.add(new THREE.Points(geometry, material));
  }
}
