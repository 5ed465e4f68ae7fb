//! URScript text into tokens, each with its line. Comments (`#` to the end of the line) and
//! whitespace, newlines included, are dropped: the parser does not need newlines (statements end
//! where their expression ends, as the controller reads them; ur_rtde's script relies on it, see
//! [`super`]), except that `return` takes a value only from its own line, so every token says
//! whether a newline came before it and whether it touches the previous token (`p[` of a pose).

use super::ScriptError;

/// Words with a meaning of their own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Keyword {
    Def,
    Thread,
    Sec,
    End,
    If,
    Elif,
    Else,
    While,
    Global,
    Local,
    Return,
    Run,
    Join,
    Kill,
    Break,
    Continue,
    Halt,
    And,
    Or,
    Xor,
    Not,
    True,
    False,
    EnterCritical,
    ExitCritical,
}

impl Keyword {
    fn from_word(word: &str) -> Option<Keyword> {
        Some(match word {
            "def" => Keyword::Def,
            "thread" => Keyword::Thread,
            "sec" => Keyword::Sec,
            "end" => Keyword::End,
            "if" => Keyword::If,
            "elif" => Keyword::Elif,
            "else" => Keyword::Else,
            "while" => Keyword::While,
            "global" => Keyword::Global,
            "local" => Keyword::Local,
            "return" => Keyword::Return,
            "run" => Keyword::Run,
            "join" => Keyword::Join,
            "kill" => Keyword::Kill,
            "break" => Keyword::Break,
            "continue" => Keyword::Continue,
            "halt" => Keyword::Halt,
            "and" => Keyword::And,
            "or" => Keyword::Or,
            "xor" => Keyword::Xor,
            "not" => Keyword::Not,
            "True" => Keyword::True,
            "False" => Keyword::False,
            "enter_critical" => Keyword::EnterCritical,
            "exit_critical" => Keyword::ExitCritical,
            _ => return None,
        })
    }
}

/// One token.
#[derive(Clone, Debug, PartialEq)]
pub enum Token {
    Int(i64),
    Float(f64),
    Str(String),
    Ident(String),
    Keyword(Keyword),
    LParen,
    RParen,
    LBracket,
    RBracket,
    Comma,
    Colon,
    Assign,
    Plus,
    Minus,
    Star,
    Slash,
    Percent,
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

impl Token {
    /// How the token reads in an error message.
    pub fn describe(&self) -> String {
        match self {
            Token::Int(v) => format!("number {v}"),
            Token::Float(v) => format!("number {v}"),
            Token::Str(s) => format!("string \"{s}\""),
            Token::Ident(name) => format!("`{name}`"),
            Token::Keyword(k) => format!("`{}`", format!("{k:?}").to_lowercase()),
            other => {
                let text = match other {
                    Token::LParen => "(",
                    Token::RParen => ")",
                    Token::LBracket => "[",
                    Token::RBracket => "]",
                    Token::Comma => ",",
                    Token::Colon => ":",
                    Token::Assign => "=",
                    Token::Plus => "+",
                    Token::Minus => "-",
                    Token::Star => "*",
                    Token::Slash => "/",
                    Token::Percent => "%",
                    Token::Eq => "==",
                    Token::Ne => "!=",
                    Token::Lt => "<",
                    Token::Le => "<=",
                    Token::Gt => ">",
                    _ => ">=",
                };
                format!("`{text}`")
            }
        }
    }
}

/// A token where it stands.
#[derive(Clone, Debug, PartialEq)]
pub struct Lexeme {
    pub token: Token,
    /// 1-based line of the token's first character.
    pub line: u32,
    /// A newline lies between this token and the previous one.
    pub after_newline: bool,
    /// No whitespace between this token and the previous one.
    pub glued: bool,
}

/// The tokens of `text`.
pub fn tokens(text: &str) -> Result<Vec<Lexeme>, ScriptError> {
    let bytes = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    let mut line: u32 = 1;
    let mut after_newline = true;
    let mut glued = false;
    while i < bytes.len() {
        let c = bytes[i];
        match c {
            b'\n' => {
                line += 1;
                after_newline = true;
                glued = false;
                i += 1;
                continue;
            }
            b' ' | b'\t' | b'\r' | 0x0c => {
                glued = false;
                i += 1;
                continue;
            }
            b'#' => {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
                glued = false;
                continue;
            }
            _ => {}
        }
        let start_line = line;
        let (token, next) = if c.is_ascii_digit() || (c == b'.' && bytes.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            number(text, i, start_line)?
        } else if c.is_ascii_alphabetic() || c == b'_' {
            let end = i + bytes[i..].iter().take_while(|b| b.is_ascii_alphanumeric() || **b == b'_').count();
            let word = &text[i..end];
            let token = Keyword::from_word(word).map_or_else(|| Token::Ident(word.to_string()), Token::Keyword);
            (token, end)
        } else if c == b'"' || c == b'\'' {
            let mut end = i + 1;
            while end < bytes.len() && bytes[end] != c {
                if bytes[end] == b'\n' {
                    return Err(ScriptError::new(start_line, "string not closed on its line"));
                }
                end += 1;
            }
            if end >= bytes.len() {
                return Err(ScriptError::new(start_line, "string not closed"));
            }
            (Token::Str(text[i + 1..end].to_string()), end + 1)
        } else {
            let two = bytes.get(i + 1).copied();
            match (c, two) {
                (b'=', Some(b'=')) => (Token::Eq, i + 2),
                (b'!', Some(b'=')) => (Token::Ne, i + 2),
                (b'<', Some(b'=')) => (Token::Le, i + 2),
                (b'>', Some(b'=')) => (Token::Ge, i + 2),
                (b'=', _) => (Token::Assign, i + 1),
                (b'<', _) => (Token::Lt, i + 1),
                (b'>', _) => (Token::Gt, i + 1),
                (b'(', _) => (Token::LParen, i + 1),
                (b')', _) => (Token::RParen, i + 1),
                (b'[', _) => (Token::LBracket, i + 1),
                (b']', _) => (Token::RBracket, i + 1),
                (b',', _) => (Token::Comma, i + 1),
                (b':', _) => (Token::Colon, i + 1),
                (b'+', _) => (Token::Plus, i + 1),
                (b'-', _) => (Token::Minus, i + 1),
                (b'*', _) => (Token::Star, i + 1),
                (b'/', _) => (Token::Slash, i + 1),
                (b'%', _) => (Token::Percent, i + 1),
                _ => {
                    let ch = text[i..].chars().next().unwrap_or('?');
                    return Err(ScriptError::new(
                        start_line,
                        format!("unexpected character `{}`", ch.escape_default()),
                    ));
                }
            }
        };
        out.push(Lexeme { token, line: start_line, after_newline, glued });
        after_newline = false;
        glued = true;
        i = next;
    }
    Ok(out)
}

/// A number starting at `i`: digits, an optional fraction and exponent. Integers that do not fit
/// in 64 bits are errors, not silently floats.
fn number(text: &str, i: usize, line: u32) -> Result<(Token, usize), ScriptError> {
    let bytes = text.as_bytes();
    let mut end = i;
    let digits = |from: usize| from + bytes[from..].iter().take_while(|b| b.is_ascii_digit()).count();
    end = digits(end);
    let mut is_float = false;
    if end < bytes.len() && bytes[end] == b'.' {
        is_float = true;
        end = digits(end + 1);
    }
    if end < bytes.len() && (bytes[end] == b'e' || bytes[end] == b'E') {
        let mut exp = end + 1;
        if exp < bytes.len() && (bytes[exp] == b'+' || bytes[exp] == b'-') {
            exp += 1;
        }
        let after = digits(exp);
        if after > exp {
            is_float = true;
            end = after;
        }
    }
    let word = &text[i..end];
    let token = if is_float {
        let v: f64 = word.parse().map_err(|_| ScriptError::new(line, format!("`{word}` is not a number")))?;
        if !v.is_finite() {
            return Err(ScriptError::new(line, format!("`{word}` is too large")));
        }
        Token::Float(v)
    } else {
        Token::Int(word.parse().map_err(|_| ScriptError::new(line, format!("integer `{word}` is too large")))?)
    };
    Ok((token, end))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinds(text: &str) -> Vec<Token> {
        tokens(text).unwrap().into_iter().map(|l| l.token).collect()
    }

    #[test]
    fn numbers_words_strings_and_operators() {
        assert_eq!(
            kinds("x = 1.5e-3 + 2 # note\nif x >= .5 and y != \"a b\":"),
            vec![
                Token::Ident("x".into()),
                Token::Assign,
                Token::Float(1.5e-3),
                Token::Plus,
                Token::Int(2),
                Token::Keyword(Keyword::If),
                Token::Ident("x".into()),
                Token::Ge,
                Token::Float(0.5),
                Token::Keyword(Keyword::And),
                Token::Ident("y".into()),
                Token::Ne,
                Token::Str("a b".into()),
                Token::Colon,
            ]
        );
    }

    #[test]
    fn lines_newlines_and_glue_are_recorded() {
        let l = tokens("a\n  p[1]\np [").unwrap();
        assert_eq!((l[0].line, l[1].line, l[5].line), (1, 2, 3));
        assert!(l[1].after_newline && !l[2].after_newline);
        assert!(l[2].glued, "`[` touches `p`");
        assert!(!l[6].glued, "`p [` has a space");
    }

    #[test]
    fn bad_text_is_an_error_with_its_line() {
        assert_eq!(tokens("x = 1\ny = \"open").unwrap_err(), ScriptError::new(2, "string not closed"));
        assert_eq!(tokens("x = $").unwrap_err(), ScriptError::new(1, "unexpected character `$`"));
        assert!(tokens("x = 99999999999999999999").unwrap_err().message.contains("too large"));
        assert!(tokens("x = 1e999").unwrap_err().message.contains("too large"));
    }
}
