// The BERT-uncased WordPiece tokenizer of the encoders' tokenizer.json
// (docs/engine-integration.md §4.1), for node and the browser.
//
//   new Tokenizer(tokenizerJson).encode(text) -> number[] ids, [CLS] ... [SEP] (no padding)

const ASCII_PUNCT = new Set("!\"#$%&'()*+,-./:;<=>?@[\\]^_`{|}~");
function isPunct(c) { return ASCII_PUNCT.has(c) || /\p{P}/u.test(c); }
function isCjk(cp) {
  return (cp >= 0x4e00 && cp <= 0x9fff) || (cp >= 0x3400 && cp <= 0x4dbf) || (cp >= 0x20000 && cp <= 0x2a6df) ||
    (cp >= 0x2a700 && cp <= 0x2b73f) || (cp >= 0x2b740 && cp <= 0x2b81f) || (cp >= 0x2b820 && cp <= 0x2ceaf) ||
    (cp >= 0xf900 && cp <= 0xfaff) || (cp >= 0x2f800 && cp <= 0x2fa1f);
}

export class Tokenizer {
  /** @param t the parsed tokenizer.json (a WordPiece model with BERT normalisation) */
  constructor(t) {
    this.vocab = new Map(Object.entries(t.model.vocab));
    this.unk = t.model.unk_token;
    this.prefix = t.model.continuing_subword_prefix;
    this.maxChars = t.model.max_input_chars_per_word;
    this.maxLen = t.truncation ? t.truncation.max_length : 512;
    // added (special) tokens are matched in the raw text first, before normalisation
    this.added = (t.added_tokens || []).filter((a) => !a.normalized).sort((a, b) => b.content.length - a.content.length);
  }

  normalize(text) {
    let s = "";
    for (const c of text) {
      const cp = c.codePointAt(0);
      if (cp === 0 || cp === 0xfffd) continue;
      if (/\s/u.test(c)) { s += " "; continue; }
      if (/\p{Cc}|\p{Cf}/u.test(c)) continue;
      s += isCjk(cp) ? ` ${c} ` : c;
    }
    return s.toLowerCase().normalize("NFD").replace(/\p{Mn}/gu, "");
  }

  words(text) {
    const out = [];
    for (const chunk of this.normalize(text).split(" ")) {
      let cur = "";
      for (const c of chunk) {
        if (isPunct(c)) { if (cur) out.push(cur); out.push(c); cur = ""; } else cur += c;
      }
      if (cur) out.push(cur);
    }
    return out;
  }

  wordpiece(word) {
    const chars = Array.from(word);
    if (chars.length > this.maxChars) return [this.vocab.get(this.unk)];
    const ids = [];
    for (let start = 0; start < chars.length;) {
      let end = chars.length, found = null;
      while (start < end) {
        const piece = (start > 0 ? this.prefix : "") + chars.slice(start, end).join("");
        if (this.vocab.has(piece)) { found = this.vocab.get(piece); break; }
        end--;
      }
      if (found === null) return [this.vocab.get(this.unk)];
      ids.push(found);
      start = end;
    }
    return ids;
  }

  pieces(text) {  // [{id}] for an added token, [{text}] for the stretches between them
    const out = [];
    let cur = "";
    for (let i = 0; i < text.length;) {
      const hit = this.added.find((a) => text.startsWith(a.content, i));
      if (hit) { if (cur) out.push({ text: cur }); out.push({ id: hit.id }); cur = ""; i += hit.content.length; }
      else { cur += text[i]; i++; }
    }
    if (cur) out.push({ text: cur });
    return out;
  }

  encode(text) {
    const ids = this.pieces(text).flatMap((p) => (p.id !== undefined ? [p.id] : this.words(p.text).flatMap((w) => this.wordpiece(w))))
      .slice(0, this.maxLen - 2);
    return [this.vocab.get("[CLS]"), ...ids, this.vocab.get("[SEP]")];
  }
}
