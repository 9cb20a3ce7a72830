// The waymarkd REST API (/api/v1, docs/web.md) with the key as a bearer token.
export class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

export class Api {
  constructor(key) {
    this.key = key;
  }

  headers() {
    return { Authorization: `Bearer ${this.key}` };
  }

  async json(path) {
    const response = await fetch(path, { headers: this.headers(), cache: 'no-cache' });
    if (!response.ok) {
      let message = `${response.status} ${response.statusText}`;
      try {
        message = (await response.json()).error.message;
      } catch {
        // not one of our JSON errors: the status line says enough
      }
      throw new ApiError(response.status, message);
    }
    return response.json();
  }

  mapPath(name, rest = '') {
    return `/api/v1/maps/${encodeURIComponent(name)}${rest}`;
  }
}
