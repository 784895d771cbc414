// Live stream client: one WebSocket per watched session, reconnecting with backoff.
// Map payloads are base64 zlib of ROS int8 cells; they are inflated with the browser's
// DecompressionStream("deflate") and applied strictly in arrival order.

import { wsUrl } from "./api.js";

function base64ToBytes(text) {
  const binary = atob(text);
  const bytes = new Uint8Array(binary.length);
  for (let i = 0; i < binary.length; i++) bytes[i] = binary.charCodeAt(i);
  return bytes;
}

/** Inflate base64(zlib(int8 cells)) into an Int8Array. */
export async function inflateCells(text) {
  const stream = new Blob([base64ToBytes(text)]).stream().pipeThrough(new DecompressionStream("deflate"));
  const buffer = await new Response(stream).arrayBuffer();
  return new Int8Array(buffer);
}

export class SessionStream {
  /**
   * @param {string} sessionId
   * @param {object} handlers  onMapFull(msg, cells), onMapDelta(msg, tiles), onPose, onScene,
   *                           onStatus, onState(state: "connecting"|"live"|"reconnecting"|"closed")
   */
  constructor(sessionId, handlers) {
    this.sessionId = sessionId;
    this.handlers = handlers;
    this.socket = null;
    this.closed = false;
    this.retryDelay = 500;
    this.mapChain = Promise.resolve();
    this.haveFullMap = false;
    this.connect();
  }

  emit(name, ...args) {
    const handler = this.handlers[name];
    if (handler) handler(...args);
  }

  connect() {
    if (this.closed) return;
    this.emit("onState", this.retryDelay > 500 ? "reconnecting" : "connecting");
    const socket = new WebSocket(wsUrl(`sessions/${encodeURIComponent(this.sessionId)}/stream`));
    this.socket = socket;
    this.haveFullMap = false;
    socket.onopen = () => {
      this.retryDelay = 500;
      this.emit("onState", "live");
    };
    socket.onmessage = (event) => this.dispatch(event.data);
    socket.onclose = (event) => {
      if (this.socket !== socket || this.closed) return;
      // 4404: the session is gone; 1008: the token was refused. Neither is worth retrying.
      if (event.code === 4404) {
        this.emit("onState", "ended");
        return;
      }
      if (event.code === 1008) {
        this.emit("onState", "unauthorized"); // the token was refused; a new one reconnects
        return;
      }
      this.emit("onState", "reconnecting");
      const delay = this.retryDelay;
      this.retryDelay = Math.min(this.retryDelay * 2, 5000);
      this.timer = setTimeout(() => this.connect(), delay);
    };
    socket.onerror = () => {};
  }

  dispatch(data) {
    let message;
    try {
      message = JSON.parse(data);
    } catch {
      return;
    }
    switch (message.type) {
      case "map_full":
        this.mapChain = this.mapChain
          .then(() => inflateCells(message.data))
          .then((cells) => {
            this.haveFullMap = true;
            this.emit("onMapFull", message, cells);
          })
          .catch((error) => this.emit("onError", error));
        break;
      case "map_delta":
        this.mapChain = this.mapChain
          .then(async () => {
            if (!this.haveFullMap) return;
            const tiles = [];
            for (const tile of message.tiles || []) {
              tiles.push({ ...tile, cells: await inflateCells(tile.data) });
            }
            this.emit("onMapDelta", message, tiles);
          })
          .catch((error) => this.emit("onError", error));
        break;
      case "pose":
        this.emit("onPose", message);
        break;
      case "scene":
        this.emit("onScene", message);
        break;
      case "status":
        this.emit("onStatus", message.session || message);
        break;
      case "error":
        this.emit("onError", new Error(message.message || message.detail || "stream error"));
        break;
      default:
        break;
    }
  }

  close() {
    this.closed = true;
    clearTimeout(this.timer);
    if (this.socket) this.socket.close();
    this.emit("onState", "closed");
  }
}
