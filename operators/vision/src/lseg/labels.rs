//! The open vocabulary: class names, synonym groups and background prompts, flattened into
//! the prompts that are embedded and the class each prompt stands for.
//!
//! Class ids follow the rest of cellflow (camera/sim, recon): `labels[i]` is id `i + 1`, and
//! 0 means "no class" — what a background prompt (`background`, `other`) resolves to.

/// Prompts and the class id each resolves to.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelSet {
    /// The class names, id = index + 1.
    pub classes: Vec<String>,
    /// Every word that is embedded (before the prompt template).
    pub words: Vec<String>,
    /// Class id of each word (0 = background).
    pub word_class: Vec<u16>,
}

impl LabelSet {
    /// `labels` are the classes (each also its own prompt); each synonym row names a class of
    /// `labels` first and then more words for it; `background` words resolve to 0.
    pub fn new(labels: &[String], synonyms: &[Vec<String>], background: &[String]) -> Result<LabelSet, String> {
        if labels.is_empty() {
            return Err("at least one label is needed".into());
        }
        if labels.len() >= u16::MAX as usize {
            return Err(format!("{} labels do not fit label16 ids", labels.len()));
        }
        let mut set = LabelSet { classes: labels.to_vec(), words: Vec::new(), word_class: Vec::new() };
        let add = |set: &mut LabelSet, word: &str, class: u16, origin: &str| -> Result<(), String> {
            let word = word.trim();
            if word.is_empty() {
                return Err(format!("{origin}: an empty word"));
            }
            if let Some(i) = set.words.iter().position(|w| w == word) {
                if set.word_class[i] != class {
                    return Err(format!("{origin}: `{word}` already stands for another class"));
                }
                return Ok(());
            }
            set.words.push(word.to_string());
            set.word_class.push(class);
            Ok(())
        };
        for (i, label) in labels.iter().enumerate() {
            if labels[..i].contains(label) {
                return Err(format!("labels: `{label}` is listed twice"));
            }
            add(&mut set, label, i as u16 + 1, "labels")?;
        }
        for (r, row) in synonyms.iter().enumerate() {
            let Some((class, words)) = row.split_first() else {
                return Err(format!("synonyms row {r} is empty"));
            };
            let id = labels.iter().position(|l| l == class).ok_or_else(|| {
                format!("synonyms row {r}: `{class}` is not one of the labels ({})", labels.join(", "))
            })?;
            for word in words {
                add(&mut set, word, id as u16 + 1, &format!("synonyms row {r}"))?;
            }
        }
        for word in background {
            add(&mut set, word, 0, "background")?;
        }
        Ok(set)
    }

    /// The prompts to embed: each word put into `template` (`{}` = the word).
    pub fn prompts(&self, template: &str) -> Vec<String> {
        self.words.iter().map(|w| template.replace("{}", w)).collect()
    }

    /// Number of class ids including 0.
    pub fn class_count(&self) -> usize {
        self.classes.len() + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(words: &[&str]) -> Vec<String> {
        words.iter().map(|w| w.to_string()).collect()
    }

    #[test]
    fn synonyms_map_words_to_their_class() {
        let set = LabelSet::new(
            &s(&["floor", "table", "agv"]),
            &[s(&["table", "desk", "workbench"]), s(&["agv", "automated guided vehicle", "mobile robot"])],
            &s(&["background"]),
        )
        .unwrap();
        assert_eq!(
            set.words,
            s(&[
                "floor",
                "table",
                "agv",
                "desk",
                "workbench",
                "automated guided vehicle",
                "mobile robot",
                "background"
            ])
        );
        assert_eq!(set.word_class, vec![1, 2, 3, 2, 2, 3, 3, 0]);
        assert_eq!(set.prompts("a {} here")[3], "a desk here");
        assert_eq!(set.class_count(), 4);
    }

    #[test]
    fn bad_vocabularies_are_named() {
        let err = LabelSet::new(&s(&["floor"]), &[s(&["table", "desk"])], &[]).unwrap_err();
        assert!(err.contains("`table` is not one of the labels"), "{err}");
        let err = LabelSet::new(&s(&["floor", "floor"]), &[], &[]).unwrap_err();
        assert!(err.contains("twice"), "{err}");
        let err = LabelSet::new(&s(&["floor", "wall"]), &[s(&["wall", "floor"])], &[]).unwrap_err();
        assert!(err.contains("another class"), "{err}");
        assert!(LabelSet::new(&[], &[], &[]).is_err());
        assert!(LabelSet::new(&s(&["floor"]), &[vec![]], &[]).is_err());
    }
}
