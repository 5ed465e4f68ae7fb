//! Tokens into a syntax tree: one program (`def name(): … end`), the functions and threads
//! defined anywhere in it (hoisted to one table, as the controller sees them), and statements.
//!
//! Statements need no separator: one ends where its expression ends (`global a = # note\n0
//! global b = 1` is two assignments, which is how ur_rtde injects its register offsets). `p[`
//! written together is a pose literal unless `p` is a parameter or an already assigned variable
//! of the function (ur_rtde's `scale_pose(p, factor)` indexes its argument `p`). Nesting is
//! bounded ([`MAX_DEPTH`]) so no text can exhaust the stack.

use std::collections::HashSet;

use super::ScriptError;
use super::lexer::{Keyword, Lexeme, Token};

/// Deepest nesting of blocks and expressions accepted.
pub const MAX_DEPTH: usize = 64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Rem,
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
    And,
    Or,
    Xor,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnOp {
    Neg,
    Not,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    Int(i64),
    Float(f64),
    Bool(bool),
    Str(String),
    Var { name: String, line: u32 },
    List(Vec<Expr>),
    Pose { items: Vec<Expr>, line: u32 },
    Index { target: Box<Expr>, index: Box<Expr>, line: u32 },
    Unary { op: UnOp, operand: Box<Expr>, line: u32 },
    Binary { op: BinOp, left: Box<Expr>, right: Box<Expr>, line: u32 },
    Call { name: String, args: Vec<Expr>, kwargs: Vec<(String, Expr)>, line: u32 },
    Run { thread: String, line: u32 },
}

/// How an assignment says where its variable lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scope {
    /// No qualifier: the compiler decides (see `compile`).
    Plain,
    Global,
    Local,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Stmt {
    Assign { name: String, indices: Vec<Expr>, value: Expr, scope: Scope, line: u32 },
    Expr { expr: Expr, line: u32 },
    If { branches: Vec<(Expr, Vec<Stmt>)>, otherwise: Vec<Stmt>, line: u32 },
    While { condition: Expr, body: Vec<Stmt>, line: u32 },
    Return { value: Option<Expr>, line: u32 },
    Break { line: u32 },
    Continue { line: u32 },
    Kill { thread: Expr, line: u32 },
    Join { thread: Expr, line: u32 },
    Halt { line: u32 },
}

/// A `def` or a `thread`.
#[derive(Clone, Debug, PartialEq)]
pub struct Function {
    pub name: String,
    pub params: Vec<String>,
    pub body: Vec<Stmt>,
    pub is_thread: bool,
    pub line: u32,
}

/// A parsed program: `functions[main]` is the program itself.
#[derive(Clone, Debug, PartialEq)]
pub struct Program {
    pub functions: Vec<Function>,
    pub main: usize,
}

/// Parses one complete program.
pub fn parse(lexemes: &[Lexeme]) -> Result<Program, ScriptError> {
    let mut parser = Parser { lexemes, at: 0, functions: Vec::new(), depth: 0, names: Vec::new() };
    let first = parser.peek().cloned().ok_or_else(|| ScriptError::new(1, "the script is empty"))?;
    let is_program = matches!(first.token, Token::Keyword(Keyword::Def | Keyword::Sec));
    if !is_program {
        return Err(ScriptError::new(first.line, "a program starts with `def name():`"));
    }
    parser.at += 1;
    let main = parser.function(false, first.line)?;
    if let Some(rest) = parser.peek() {
        return Err(ScriptError::new(rest.line, format!("{} after the end of the program", rest.token.describe())));
    }
    let mut seen = HashSet::new();
    for f in &parser.functions {
        if !seen.insert(f.name.as_str()) {
            return Err(ScriptError::new(f.line, format!("`{}` is defined twice", f.name)));
        }
    }
    Ok(Program { functions: parser.functions, main })
}

struct Parser<'a> {
    lexemes: &'a [Lexeme],
    at: usize,
    functions: Vec<Function>,
    depth: usize,
    /// Per function being parsed: its parameters and the variables assigned so far.
    names: Vec<HashSet<String>>,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Lexeme> {
        self.lexemes.get(self.at)
    }

    fn peek_token(&self) -> Option<&Token> {
        self.peek().map(|l| &l.token)
    }

    fn line(&self) -> u32 {
        self.peek().or(self.lexemes.last()).map_or(1, |l| l.line)
    }

    fn next(&mut self) -> Result<&Lexeme, ScriptError> {
        let line = self.line();
        let l = self.lexemes.get(self.at).ok_or_else(|| ScriptError::new(line, "the script ends too early"))?;
        self.at += 1;
        Ok(l)
    }

    fn eat(&mut self, token: &Token) -> bool {
        if self.peek_token() == Some(token) {
            self.at += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, token: Token, context: &str) -> Result<(), ScriptError> {
        if self.eat(&token) {
            return Ok(());
        }
        let line = self.line();
        let found = self.peek().map_or("the end of the script".to_string(), |l| l.token.describe());
        Err(ScriptError::new(line, format!("expected {} {context}, found {found}", token.describe())))
    }

    fn ident(&mut self, what: &str) -> Result<String, ScriptError> {
        let line = self.line();
        match self.next()?.token.clone() {
            Token::Ident(name) => Ok(name),
            other => Err(ScriptError::new(line, format!("expected {what}, found {}", other.describe()))),
        }
    }

    fn deeper(&mut self) -> Result<(), ScriptError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(ScriptError::new(self.line(), format!("nested more than {MAX_DEPTH} deep")));
        }
        Ok(())
    }

    /// After `def`/`thread`: `name(params): body end`. Returns its index in the table.
    fn function(&mut self, is_thread: bool, line: u32) -> Result<usize, ScriptError> {
        self.deeper()?;
        let name = self.ident("a function name")?;
        self.expect(Token::LParen, "after the function name")?;
        let mut params = Vec::new();
        if !self.eat(&Token::RParen) {
            loop {
                params.push(self.ident("a parameter name")?);
                if self.eat(&Token::RParen) {
                    break;
                }
                self.expect(Token::Comma, "between parameters")?;
            }
        }
        self.expect(Token::Colon, "after the parameter list")?;
        self.names.push(params.iter().cloned().collect());
        let body = self.block(&[Keyword::End])?;
        self.names.pop();
        self.at += 1; // `end`
        self.depth -= 1;
        self.functions.push(Function { name, params, body, is_thread, line });
        Ok(self.functions.len() - 1)
    }

    /// Statements until one of `stops` (not consumed).
    fn block(&mut self, stops: &[Keyword]) -> Result<Vec<Stmt>, ScriptError> {
        let mut body = Vec::new();
        loop {
            match self.peek_token() {
                Some(Token::Keyword(k)) if stops.contains(k) => return Ok(body),
                None => {
                    let expected: Vec<String> =
                        stops.iter().map(|k| format!("`{}`", format!("{k:?}").to_lowercase())).collect();
                    return Err(ScriptError::new(
                        self.line(),
                        format!("the script ends before {}", expected.join(" or ")),
                    ));
                }
                _ => {}
            }
            if let Some(stmt) = self.statement()? {
                body.push(stmt);
            }
        }
    }

    fn statement(&mut self) -> Result<Option<Stmt>, ScriptError> {
        let l = self.next()?.clone();
        let line = l.line;
        let stmt = match l.token {
            Token::Keyword(Keyword::Def) => {
                self.function(false, line)?;
                return Ok(None);
            }
            Token::Keyword(Keyword::Thread) => {
                self.function(true, line)?;
                return Ok(None);
            }
            Token::Keyword(Keyword::EnterCritical | Keyword::ExitCritical) => return Ok(None),
            Token::Keyword(Keyword::If) => self.if_statement(line)?,
            Token::Keyword(Keyword::Run) => {
                // `run t()` on its own: the thread's handle is dropped.
                self.at -= 1;
                Stmt::Expr { expr: self.expression()?, line }
            }
            Token::Keyword(Keyword::While) => {
                self.deeper()?;
                let condition = self.expression()?;
                self.expect(Token::Colon, "after the `while` condition")?;
                let body = self.block(&[Keyword::End])?;
                self.at += 1;
                self.depth -= 1;
                Stmt::While { condition, body, line }
            }
            Token::Keyword(Keyword::Return) => {
                let same_line =
                    self.peek().is_some_and(|n| !n.after_newline && !matches!(n.token, Token::Keyword(Keyword::End)));
                let value = if same_line { Some(self.expression()?) } else { None };
                Stmt::Return { value, line }
            }
            Token::Keyword(Keyword::Break) => Stmt::Break { line },
            Token::Keyword(Keyword::Continue) => Stmt::Continue { line },
            Token::Keyword(Keyword::Halt) => Stmt::Halt { line },
            Token::Keyword(Keyword::Kill) => Stmt::Kill { thread: self.expression()?, line },
            Token::Keyword(Keyword::Join) => Stmt::Join { thread: self.expression()?, line },
            Token::Keyword(k @ (Keyword::Global | Keyword::Local)) => {
                let name = self.ident("a variable name")?;
                let scope = if k == Keyword::Global { Scope::Global } else { Scope::Local };
                self.expect(Token::Assign, &format!("after `{name}`"))?;
                let value = self.expression()?;
                self.assigned(&name);
                Stmt::Assign { name, indices: Vec::new(), value, scope, line }
            }
            Token::Ident(name) => {
                if self.peek_token() == Some(&Token::LParen) {
                    let expr = self.call(name, line)?;
                    let expr = self.postfix(expr)?;
                    Stmt::Expr { expr, line }
                } else {
                    let mut indices = Vec::new();
                    while self.eat(&Token::LBracket) {
                        indices.push(self.expression()?);
                        self.expect(Token::RBracket, "after an index")?;
                    }
                    self.expect(Token::Assign, &format!("after `{name}` (a statement is an assignment or a call)"))?;
                    let value = self.expression()?;
                    self.assigned(&name);
                    Stmt::Assign { name, indices, value, scope: Scope::Plain, line }
                }
            }
            other => {
                return Err(ScriptError::new(line, format!("a statement cannot start with {}", other.describe())));
            }
        };
        Ok(Some(stmt))
    }

    fn assigned(&mut self, name: &str) {
        if let Some(names) = self.names.last_mut() {
            names.insert(name.to_string());
        }
    }

    fn if_statement(&mut self, line: u32) -> Result<Stmt, ScriptError> {
        self.deeper()?;
        let mut branches = Vec::new();
        let mut otherwise = Vec::new();
        loop {
            let condition = self.expression()?;
            self.expect(Token::Colon, "after the condition")?;
            let body = self.block(&[Keyword::Elif, Keyword::Else, Keyword::End])?;
            branches.push((condition, body));
            match self.next()?.token {
                Token::Keyword(Keyword::Elif) => continue,
                Token::Keyword(Keyword::Else) => {
                    self.expect(Token::Colon, "after `else`")?;
                    otherwise = self.block(&[Keyword::End])?;
                    self.at += 1;
                    break;
                }
                _ => break, // `end`
            }
        }
        self.depth -= 1;
        Ok(Stmt::If { branches, otherwise, line })
    }

    fn expression(&mut self) -> Result<Expr, ScriptError> {
        self.deeper()?;
        let e = self.or_expr();
        self.depth -= 1;
        e
    }

    fn binary_level(
        &mut self,
        ops: &[(Token, BinOp)],
        next: fn(&mut Self) -> Result<Expr, ScriptError>,
    ) -> Result<Expr, ScriptError> {
        let mut left = next(self)?;
        // Each operator of a chain makes the tree one deeper: counted like nesting.
        let mut chain = 0;
        let result = loop {
            let Some(&(_, op)) = ops.iter().find(|(t, _)| self.peek_token() == Some(t)) else { break Ok(left) };
            let line = self.line();
            self.at += 1;
            if let Err(e) = self.deeper() {
                break Err(e);
            }
            chain += 1;
            let right = match next(self) {
                Ok(right) => right,
                Err(e) => break Err(e),
            };
            left = Expr::Binary { op, left: Box::new(left), right: Box::new(right), line };
        };
        self.depth -= chain;
        result
    }

    fn or_expr(&mut self) -> Result<Expr, ScriptError> {
        self.binary_level(
            &[(Token::Keyword(Keyword::Or), BinOp::Or), (Token::Keyword(Keyword::Xor), BinOp::Xor)],
            Self::and_expr,
        )
    }

    fn and_expr(&mut self) -> Result<Expr, ScriptError> {
        self.binary_level(&[(Token::Keyword(Keyword::And), BinOp::And)], Self::not_expr)
    }

    fn not_expr(&mut self) -> Result<Expr, ScriptError> {
        if self.peek_token() == Some(&Token::Keyword(Keyword::Not)) {
            let line = self.line();
            self.at += 1;
            self.deeper()?;
            let operand = self.not_expr()?;
            self.depth -= 1;
            return Ok(Expr::Unary { op: UnOp::Not, operand: Box::new(operand), line });
        }
        self.comparison()
    }

    fn comparison(&mut self) -> Result<Expr, ScriptError> {
        self.binary_level(
            &[
                (Token::Eq, BinOp::Eq),
                (Token::Ne, BinOp::Ne),
                (Token::Lt, BinOp::Lt),
                (Token::Le, BinOp::Le),
                (Token::Gt, BinOp::Gt),
                (Token::Ge, BinOp::Ge),
            ],
            Self::sum,
        )
    }

    fn sum(&mut self) -> Result<Expr, ScriptError> {
        self.binary_level(&[(Token::Plus, BinOp::Add), (Token::Minus, BinOp::Sub)], Self::product)
    }

    fn product(&mut self) -> Result<Expr, ScriptError> {
        self.binary_level(
            &[(Token::Star, BinOp::Mul), (Token::Slash, BinOp::Div), (Token::Percent, BinOp::Rem)],
            Self::unary,
        )
    }

    fn unary(&mut self) -> Result<Expr, ScriptError> {
        let line = self.line();
        if self.eat(&Token::Minus) {
            self.deeper()?;
            let operand = self.unary()?;
            self.depth -= 1;
            return Ok(Expr::Unary { op: UnOp::Neg, operand: Box::new(operand), line });
        }
        if self.eat(&Token::Plus) {
            self.deeper()?;
            let operand = self.unary();
            self.depth -= 1;
            return operand;
        }
        let primary = self.primary()?;
        self.postfix(primary)
    }

    fn postfix(&mut self, mut expr: Expr) -> Result<Expr, ScriptError> {
        while self.peek_token() == Some(&Token::LBracket) {
            let line = self.line();
            self.at += 1;
            let index = self.expression()?;
            self.expect(Token::RBracket, "after an index")?;
            expr = Expr::Index { target: Box::new(expr), index: Box::new(index), line };
        }
        Ok(expr)
    }

    fn primary(&mut self) -> Result<Expr, ScriptError> {
        let l = self.next()?.clone();
        let line = l.line;
        Ok(match l.token {
            Token::Int(v) => Expr::Int(v),
            Token::Float(v) => Expr::Float(v),
            Token::Str(s) => Expr::Str(s),
            Token::Keyword(Keyword::True) => Expr::Bool(true),
            Token::Keyword(Keyword::False) => Expr::Bool(false),
            Token::Keyword(Keyword::Run) => {
                let thread = self.ident("a thread name after `run`")?;
                self.expect(Token::LParen, "after the thread name")?;
                self.expect(Token::RParen, "(threads take no arguments)")?;
                Expr::Run { thread, line }
            }
            Token::LParen => {
                let inner = self.expression()?;
                self.expect(Token::RParen, "to close `(`")?;
                inner
            }
            Token::LBracket => Expr::List(self.items()?),
            Token::Ident(name) => {
                let next = self.peek();
                let pose_literal = name == "p"
                    && next.is_some_and(|n| n.glued && n.token == Token::LBracket)
                    && !self.names.last().is_some_and(|names| names.contains("p"));
                if pose_literal {
                    self.at += 1;
                    Expr::Pose { items: self.items()?, line }
                } else if self.peek_token() == Some(&Token::LParen) {
                    self.call(name, line)?
                } else {
                    Expr::Var { name, line }
                }
            }
            other => return Err(ScriptError::new(line, format!("expected a value, found {}", other.describe()))),
        })
    }

    /// After `[`: comma-separated expressions and `]`.
    fn items(&mut self) -> Result<Vec<Expr>, ScriptError> {
        let mut items = Vec::new();
        if self.eat(&Token::RBracket) {
            return Ok(items);
        }
        loop {
            items.push(self.expression()?);
            if self.eat(&Token::RBracket) {
                return Ok(items);
            }
            self.expect(Token::Comma, "between list items")?;
        }
    }

    /// `name(` … `)` with positional arguments first, then `key=value` ones.
    fn call(&mut self, name: String, line: u32) -> Result<Expr, ScriptError> {
        self.expect(Token::LParen, "")?;
        let mut args = Vec::new();
        let mut kwargs: Vec<(String, Expr)> = Vec::new();
        if !self.eat(&Token::RParen) {
            loop {
                let keyword = match (self.peek_token(), self.lexemes.get(self.at + 1).map(|l| &l.token)) {
                    (Some(Token::Ident(key)), Some(Token::Assign)) => Some(key.clone()),
                    _ => None,
                };
                if let Some(key) = keyword {
                    self.at += 2;
                    if kwargs.iter().any(|(k, _)| *k == key) {
                        return Err(ScriptError::new(line, format!("argument `{key}` given twice")));
                    }
                    kwargs.push((key, self.expression()?));
                } else if kwargs.is_empty() {
                    args.push(self.expression()?);
                } else {
                    return Err(ScriptError::new(self.line(), "a positional argument after a keyword argument"));
                }
                if self.eat(&Token::RParen) {
                    break;
                }
                self.expect(Token::Comma, "between arguments")?;
            }
        }
        Ok(Expr::Call { name, args, kwargs, line })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::urscript::lexer::tokens;

    fn program(text: &str) -> Result<Program, ScriptError> {
        parse(&tokens(text)?)
    }

    #[test]
    fn functions_threads_and_blocks() {
        let p = program(
            "def main():\n  global n = 0\n  def add(a, b):\n    return a + b\n  end\n  thread t():\n    while True:\n      sync()\n    end\n  end\n  if n == 0:\n    n = add(1, 2)\n  elif n < 0:\n    n = -n\n  else:\n    halt\n  end\nend\n",
        )
        .unwrap();
        let names: Vec<&str> = p.functions.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["add", "t", "main"]);
        assert_eq!(p.main, 2);
        assert!(p.functions[1].is_thread);
        assert_eq!(p.functions[0].params, ["a", "b"]);
        let main = &p.functions[2].body;
        assert_eq!(main.len(), 2);
        assert!(
            matches!(&main[1], Stmt::If { branches, otherwise, .. } if branches.len() == 2 && otherwise.len() == 1)
        );
    }

    #[test]
    fn precedence_and_keyword_arguments() {
        let p = program("def m():\n  x = 1 + 2 * 3 == 7 and not False\n  servoj(q, t=0.002, gain=300)\nend\n").unwrap();
        let Stmt::Assign { value, .. } = &p.functions[0].body[0] else { panic!() };
        let Expr::Binary { op: BinOp::And, left, .. } = value else { panic!("{value:?}") };
        assert!(matches!(**left, Expr::Binary { op: BinOp::Eq, .. }));
        let Stmt::Expr { expr: Expr::Call { args, kwargs, .. }, .. } = &p.functions[0].body[1] else { panic!() };
        assert_eq!(args.len(), 1);
        assert_eq!(kwargs.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>(), ["t", "gain"]);
    }

    #[test]
    fn statements_need_no_separator_and_return_takes_its_own_line() {
        // ur_rtde writes a register offset on the line after a comment, followed by the next
        // statement.
        let p = program("def m():\n  global a = # offset\n0    global b = 1\n  def f():\n    return\n  end\nend\n")
            .unwrap();
        let main = &p.functions[p.main].body;
        assert_eq!(main.len(), 2);
        assert!(matches!(&main[0], Stmt::Assign { name, value: Expr::Int(0), .. } if name == "a"));
        assert!(matches!(&p.functions[0].body[0], Stmt::Return { value: None, .. }));
    }

    #[test]
    fn p_bracket_is_a_pose_unless_p_is_a_variable() {
        let p = program(
            "def m():\n  x = p[0, 0, 0.1, 0, 0, 0]\n  def s(p, k):\n    p[0] = p[0] * k\n    return p\n  end\nend\n",
        )
        .unwrap();
        let Stmt::Assign { value, .. } = &p.functions[1].body[0] else { panic!() };
        assert!(matches!(value, Expr::Pose { items, .. } if items.len() == 6));
        let Stmt::Assign { name, indices, value, .. } = &p.functions[0].body[0] else { panic!() };
        assert_eq!((name.as_str(), indices.len()), ("p", 1));
        assert!(matches!(value, Expr::Binary { op: BinOp::Mul, .. }));
    }

    #[test]
    fn mistakes_name_their_line() {
        let err = program("def m():\n  x = \n  y = 1\nend\n").unwrap_err();
        assert_eq!(err.line, 3, "{err}");
        assert!(program("def m():\n  if x\n    y = 1\n  end\nend\n").unwrap_err().message.contains("expected `:`"));
        assert!(program("def m():\n  x = 1\n").unwrap_err().message.contains("ends before `end`"));
        assert!(program("x = 1\n").unwrap_err().message.contains("def name()"));
        assert!(program("def m():\nend\ndef n():\nend\n").unwrap_err().message.contains("after the end"));
        assert!(
            program("def m():\n  def f():\n  end\n  def f():\n  end\nend\n").unwrap_err().message.contains("twice")
        );
        let deep = format!("def m():\n  x = {}1{}\nend\n", "(".repeat(100), ")".repeat(100));
        assert!(program(&deep).unwrap_err().message.contains("nested more than"));
        let long = format!("def m():\n  x = 1{}\nend\n", " + 1".repeat(100));
        assert!(program(&long).unwrap_err().message.contains("nested more than"));
    }
}
