// The waymarkd REST API (/api/v1, docs/web.md) with the key as a bearer token.
const FETCH_RETRIES = 4;

// fetch, retried when the request fails at the network level (the browser
// reports ERR_NETWORK_CHANGED when an interface of the machine changes, even
// for loopback). HTTP errors are answers and are not retried.
export async function fetchRetrying(url, options = {}) {
  for (let attempt = 0; ; ++attempt) {
    try {
      return await fetch(url, options);
    } catch (error) {
      if ((options.signal && options.signal.aborted) || attempt >= FETCH_RETRIES) throw error;
      await new Promise((resolve) => setTimeout(resolve, 200 * 2 ** attempt));
    }
  }
}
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
    const response = await fetchRetrying(path, { headers: this.headers(), cache: 'no-cache' });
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
