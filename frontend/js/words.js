// Descriptions as people read them, and the rules of building one from word chips: lexicon
// words, at most one relation word, and the landmark's words after it ("red next_to blue").
// The stored words stay the lexicon's (next_to); only what is shown reads "next to".

const RELATION_LABELS = {
  next_to: "next to",
  left_of: "left of",
  right_of: "right of",
  behind: "behind",
  in_front_of: "in front of",
  on: "on",
};

/** How a lexicon or relation word reads: "next_to" → "next to". */
export function wordLabel(word) {
  return RELATION_LABELS[word] || String(word).replaceAll("_", " ");
}

/** A stored description ("red next_to blue") as a sentence ("red next to blue"). */
export function readable(description) {
  return String(description).split(/\s+/).filter(Boolean).map(wordLabel).join(" ");
}

/** The description's parts: {referent, relation, landmark}; relation is null for a plain one. */
export function partsOf(words, relations) {
  const at = words.findIndex((w) => relations.includes(w));
  if (at < 0) return { referent: [...words], relation: null, landmark: [] };
  return { referent: words.slice(0, at), relation: words[at], landmark: words.slice(at + 1) };
}

/** Lexicon words (not relation words) in the description. */
export function lexiconCount(words, relations) {
  return words.filter((w) => !relations.includes(w)).length;
}

/** Drop repeats within a part, keeping the first of each. */
function tidy(words, relations) {
  const { referent, relation, landmark } = partsOf(words, relations);
  const unique = (part) => [...new Set(part)];
  return relation ? [...unique(referent), relation, ...unique(landmark)] : unique(referent);
}

/** Remove the word at index; a removed relation's landmark words join the referent. */
export function removeAt(words, index, relations) {
  return tidy(words.filter((_, i) => i !== index), relations);
}

/** Whether a chip shows pressed: a relation while chosen, a word while in the part being built. */
export function isPressed(words, word, relations) {
  const { referent, relation, landmark } = partsOf(words, relations);
  if (relations.includes(word)) return relation === word;
  return (relation ? landmark : referent).includes(word);
}

/**
 * The description after a click on a chip: {words, refused}. A word goes into the part being
 * built (the landmark once a relation is chosen) or leaves it if it is there; a relation is
 * added once, or removed. refused says why nothing changed.
 */
export function clickWord(words, word, relations, maxWords) {
  const { relation, landmark, referent } = partsOf(words, relations);
  if (relations.includes(word)) {
    if (relation === word) return { words: removeAt(words, words.indexOf(word), relations), refused: null };
    if (relation) {
      return { words, refused: `One relation per description: click “${wordLabel(relation)}” again to remove it first.` };
    }
    return { words: [...words, word], refused: null };
  }
  const part = relation ? landmark : referent;
  if (part.includes(word)) {
    const offset = relation ? referent.length + 1 : 0;
    return { words: removeAt(words, offset + part.indexOf(word), relations), refused: null };
  }
  if (lexiconCount(words, relations) >= maxWords) {
    return { words, refused: `At most ${maxWords} words: click a chosen word to remove it.` };
  }
  return { words: [...words, word], refused: null };
}

/** A hint for what to do next, or "" when the description can be sent as it is. */
export function nextStep(words, relations) {
  const { relation, landmark } = partsOf(words, relations);
  if (relation && landmark.length === 0) {
    return `Now click words for the other block, the one yours is ${wordLabel(relation)}.`;
  }
  return "";
}
