"""The nine impression scales a variant is rated on: seven-point semantic-differential scales.

The paper names the nine dimensions of the impression of a dance (after its reference [5]): beauty,
brightness, vigor, firmness, harmony, weight, complexity, size and originality. It says each was given
to the performers as a pair of an adjective (or adverb) and its negative, taken from Shiba's study
(its reference [1]), but it does not print the pairs. Where the paper itself uses a pole's word for an
impression (Figure 5's "gloomy" dance, Figure 6's "cheerful" one, "elegance", "dynamics" and
"weakness" in section 3), that word is the pole here; the other poles are the dimension's plain
antonyms. `source` says which: "paper" (both words the paper's), "paper+antonym" (one), "antonym".

A rating is an integer 1..7: 1 the `low` word, 7 the `high` word, 4 neither.
"""

from __future__ import annotations

from dataclasses import dataclass

POINTS = 7  # seven-point scales
NEUTRAL = 4


@dataclass(frozen=True)
class Scale:
    key: str  # the dimension, as the paper names it (the rating's column: rating:<key>)
    low: str  # the word at 1
    high: str  # the word at 7
    source: str

    def as_dict(self) -> dict[str, object]:
        return {"key": self.key, "low": self.low, "high": self.high, "source": self.source, "points": POINTS}


SCALES: tuple[Scale, ...] = (
    Scale("beauty", "inelegant", "elegant", "paper+antonym"),
    Scale("brightness", "gloomy", "cheerful", "paper"),
    Scale("vigor", "weak", "dynamic", "paper"),
    Scale("firmness", "soft", "firm", "antonym"),
    Scale("harmony", "discordant", "harmonious", "antonym"),
    Scale("weight", "light", "heavy", "antonym"),
    Scale("complexity", "simple", "complex", "antonym"),
    Scale("size", "small", "large", "antonym"),
    Scale("originality", "ordinary", "original", "antonym"),
)
SCALE_KEYS = tuple(s.key for s in SCALES)
