//! The syntax tree into instructions of one stack machine per function, every variable resolved
//! at compile time to a local slot or a global (the scoping rules are in [`super`]).
//!
//! Calls to the program's own functions are resolved here (keyword arguments to parameter
//! positions); any other name is a built-in, looked up when it runs, so a function the
//! interpreter lacks stops the program only if the script reaches it
//! ([`Compiled::unknown_functions`] lists them beforehand).

use std::collections::{HashMap, HashSet};

use super::ScriptError;
use super::interpreter::is_builtin;
use super::lexer::tokens;
use super::parser::{BinOp, Expr, Function, Program, Scope, Stmt, UnOp, parse};
use super::value::Value;

/// Where a variable lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Var {
    Local(usize),
    Global(usize),
}

#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    Const(Value),
    Load(Var),
    Store(Var),
    /// Pops the value and `depth` indices (pushed first), assigns into the variable.
    StoreIndex(Var, usize),
    MakeList(usize),
    MakePose,
    Index,
    Unary(UnOp),
    Binary(BinOp),
    Jump(usize),
    JumpIfFalse(usize),
    /// `and`/`or`: when the left value decides (false for `and`, true for `or`), jump with it on
    /// the stack; otherwise drop it and evaluate the right side.
    ShortCircuit {
        op: BinOp,
        to: usize,
    },
    Call {
        function: usize,
        args: usize,
    },
    CallBuiltin {
        name: String,
        args: usize,
        keywords: Vec<String>,
    },
    Return,
    Pop,
    Run(usize),
    Kill,
    Join,
    Halt,
}

#[derive(Clone, Debug, PartialEq)]
pub struct CompiledFunction {
    pub name: String,
    pub params: Vec<String>,
    /// Names of the local slots (parameters first).
    pub locals: Vec<String>,
    pub code: Vec<Op>,
    /// Source line of each instruction.
    pub lines: Vec<u32>,
    pub is_thread: bool,
}

/// A program ready to run.
#[derive(Clone, Debug, PartialEq)]
pub struct Compiled {
    /// The name after `def` of the program.
    pub name: String,
    pub functions: Vec<CompiledFunction>,
    pub main: usize,
    pub globals: Vec<String>,
    /// Functions the program calls that are neither its own nor built in, sorted.
    pub unknown_functions: Vec<String>,
}

impl Compiled {
    /// Lexes, parses and compiles one program.
    pub fn from_text(text: &str) -> Result<Compiled, ScriptError> {
        compile(&parse(&tokens(text)?)?)
    }
}

pub fn compile(program: &Program) -> Result<Compiled, ScriptError> {
    let by_name: HashMap<&str, usize> =
        program.functions.iter().enumerate().map(|(i, f)| (f.name.as_str(), i)).collect();
    // Globals: every name declared `global` anywhere, and what the program's body assigns.
    let mut global_names: Vec<String> = Vec::new();
    let mut global_index: HashMap<String, usize> = HashMap::new();
    let mut declare = |name: &str, names: &mut Vec<String>| {
        if !global_index.contains_key(name) {
            global_index.insert(name.to_string(), names.len());
            names.push(name.to_string());
        }
    };
    for f in &program.functions {
        visit_assignments(&f.body, &mut |name, scope| {
            if scope == Scope::Global {
                declare(name, &mut global_names);
            }
        });
    }
    let main = &program.functions[program.main];
    let mut main_locals = HashSet::new();
    visit_assignments(&main.body, &mut |name, scope| {
        if scope == Scope::Local {
            main_locals.insert(name.to_string());
        }
    });
    visit_assignments(&main.body, &mut |name, scope| {
        if scope == Scope::Plain && !main_locals.contains(name) {
            declare(name, &mut global_names);
        }
    });
    let declared: HashSet<String> = global_names.iter().cloned().collect();
    let mut globals = Globals { names: global_names, index: global_index, declared };
    let mut unknown = HashSet::new();
    let mut functions = Vec::with_capacity(program.functions.len());
    for (i, f) in program.functions.iter().enumerate() {
        let mut c = FunctionCompiler::new(f, i == program.main, &by_name, program, &mut globals, &mut unknown);
        c.block(&f.body)?;
        c.emit(Op::Const(Value::None), f.line);
        c.emit(Op::Return, f.line);
        functions.push(CompiledFunction {
            name: f.name.clone(),
            params: f.params.clone(),
            locals: c.local_names,
            code: c.code,
            lines: c.lines,
            is_thread: f.is_thread,
        });
    }
    let mut unknown_functions: Vec<String> = unknown.into_iter().collect();
    unknown_functions.sort();
    Ok(Compiled { name: main.name.clone(), functions, main: program.main, globals: globals.names, unknown_functions })
}

/// Calls `f(name, scope)` for every assignment in `body`, nested blocks included.
fn visit_assignments(body: &[Stmt], f: &mut impl FnMut(&str, Scope)) {
    for stmt in body {
        match stmt {
            Stmt::Assign { name, scope, .. } => f(name, *scope),
            Stmt::If { branches, otherwise, .. } => {
                for (_, b) in branches {
                    visit_assignments(b, f);
                }
                visit_assignments(otherwise, f);
            }
            Stmt::While { body, .. } => visit_assignments(body, f),
            _ => {}
        }
    }
}

struct Globals {
    names: Vec<String>,
    index: HashMap<String, usize>,
    /// The globals the program declares (fixed before any function is compiled, so whether a
    /// function's variable is local does not depend on the order functions are compiled in).
    declared: HashSet<String>,
}

impl Globals {
    fn get(&mut self, name: &str) -> usize {
        if let Some(&i) = self.index.get(name) {
            return i;
        }
        self.index.insert(name.to_string(), self.names.len());
        self.names.push(name.to_string());
        self.names.len() - 1
    }
}

struct Loop {
    start: usize,
    breaks: Vec<usize>,
}

struct FunctionCompiler<'a> {
    code: Vec<Op>,
    lines: Vec<u32>,
    local_names: Vec<String>,
    locals: HashMap<String, usize>,
    /// Names this function assigns that are global.
    global_here: HashSet<String>,
    loops: Vec<Loop>,
    /// Line of the statement being compiled.
    line: u32,
    by_name: &'a HashMap<&'a str, usize>,
    program: &'a Program,
    globals: &'a mut Globals,
    unknown: &'a mut HashSet<String>,
}

impl<'a> FunctionCompiler<'a> {
    fn new(
        f: &'a Function,
        is_main: bool,
        by_name: &'a HashMap<&'a str, usize>,
        program: &'a Program,
        globals: &'a mut Globals,
        unknown: &'a mut HashSet<String>,
    ) -> FunctionCompiler<'a> {
        let mut c = FunctionCompiler {
            code: Vec::new(),
            lines: Vec::new(),
            local_names: Vec::new(),
            locals: HashMap::new(),
            global_here: HashSet::new(),
            loops: Vec::new(),
            line: f.line,
            by_name,
            program,
            globals,
            unknown,
        };
        for p in &f.params {
            c.local(p);
        }
        let mut assigned: Vec<(String, Scope)> = Vec::new();
        visit_assignments(&f.body, &mut |name, scope| assigned.push((name.to_string(), scope)));
        for (name, scope) in &assigned {
            if *scope == Scope::Global {
                c.global_here.insert(name.clone());
            }
        }
        for (name, scope) in assigned {
            let local = match scope {
                Scope::Local => true,
                Scope::Global => false,
                Scope::Plain => !is_main && !c.global_here.contains(&name) && !c.globals.declared.contains(&name),
            };
            if local {
                c.local(&name);
            }
        }
        c
    }

    fn local(&mut self, name: &str) -> usize {
        if let Some(&slot) = self.locals.get(name) {
            return slot;
        }
        self.locals.insert(name.to_string(), self.local_names.len());
        self.local_names.push(name.to_string());
        self.local_names.len() - 1
    }

    fn var(&mut self, name: &str) -> Var {
        match self.locals.get(name) {
            Some(&slot) => Var::Local(slot),
            None => Var::Global(self.globals.get(name)),
        }
    }

    fn emit(&mut self, op: Op, line: u32) -> usize {
        self.code.push(op);
        self.lines.push(line);
        self.code.len() - 1
    }

    fn patch(&mut self, at: usize, to: usize) {
        match &mut self.code[at] {
            Op::Jump(t) | Op::JumpIfFalse(t) | Op::ShortCircuit { to: t, .. } => *t = to,
            _ => {}
        }
    }

    fn block(&mut self, body: &[Stmt]) -> Result<(), ScriptError> {
        body.iter().try_for_each(|s| self.statement(s))
    }

    fn statement(&mut self, stmt: &Stmt) -> Result<(), ScriptError> {
        self.line = statement_line(stmt);
        match stmt {
            Stmt::Assign { name, indices, value, line, .. } => {
                let var = self.var(name);
                for index in indices {
                    self.expr(index)?;
                }
                self.expr(value)?;
                let op = if indices.is_empty() { Op::Store(var) } else { Op::StoreIndex(var, indices.len()) };
                self.emit(op, *line);
            }
            Stmt::Expr { expr, line } => {
                self.expr(expr)?;
                self.emit(Op::Pop, *line);
            }
            Stmt::If { branches, otherwise, line } => {
                let mut ends = Vec::new();
                for (condition, body) in branches {
                    let line = match line_of(condition) {
                        0 => *line,
                        l => l,
                    };
                    self.line = line;
                    self.expr(condition)?;
                    let skip = self.emit(Op::JumpIfFalse(0), line);
                    self.block(body)?;
                    ends.push(self.emit(Op::Jump(0), line));
                    let next = self.code.len();
                    self.patch(skip, next);
                }
                self.block(otherwise)?;
                let end = self.code.len();
                for at in ends {
                    self.patch(at, end);
                }
            }
            Stmt::While { condition, body, line } => {
                let start = self.code.len();
                self.expr(condition)?;
                let exit = self.emit(Op::JumpIfFalse(0), *line);
                self.loops.push(Loop { start, breaks: vec![exit] });
                self.block(body)?;
                self.emit(Op::Jump(start), *line);
                let end = self.code.len();
                for at in self.loops.pop().map(|l| l.breaks).unwrap_or_default() {
                    self.patch(at, end);
                }
            }
            Stmt::Return { value, line } => {
                match value {
                    Some(v) => self.expr(v)?,
                    None => {
                        self.emit(Op::Const(Value::None), *line);
                    }
                }
                self.emit(Op::Return, *line);
            }
            Stmt::Break { line } => {
                let at = self.emit(Op::Jump(0), *line);
                let l = self.loops.last_mut().ok_or_else(|| ScriptError::new(*line, "`break` outside a loop"))?;
                l.breaks.push(at);
            }
            Stmt::Continue { line } => {
                let start = self
                    .loops
                    .last()
                    .map(|l| l.start)
                    .ok_or_else(|| ScriptError::new(*line, "`continue` outside a loop"))?;
                self.emit(Op::Jump(start), *line);
            }
            Stmt::Kill { thread, line } => {
                self.expr(thread)?;
                self.emit(Op::Kill, *line);
            }
            Stmt::Join { thread, line } => {
                self.expr(thread)?;
                self.emit(Op::Join, *line);
            }
            Stmt::Halt { line } => {
                self.emit(Op::Halt, *line);
            }
        }
        Ok(())
    }

    fn expr(&mut self, expr: &Expr) -> Result<(), ScriptError> {
        // Literals carry no line: they count on the line of the statement they are in.
        let line = match line_of(expr) {
            0 => self.line,
            l => l,
        };
        match expr {
            Expr::Int(v) => {
                self.emit(Op::Const(Value::Int(*v)), line);
            }
            Expr::Float(v) => {
                self.emit(Op::Const(Value::Float(*v)), line);
            }
            Expr::Bool(v) => {
                self.emit(Op::Const(Value::Bool(*v)), line);
            }
            Expr::Str(s) => {
                self.emit(Op::Const(Value::Str(s.clone())), line);
            }
            Expr::Var { name, .. } => {
                let var = self.var(name);
                self.emit(Op::Load(var), line);
            }
            Expr::List(items) => {
                if items.len() > super::value::MAX_LIST {
                    return Err(ScriptError::new(line, "list too long"));
                }
                for item in items {
                    self.expr(item)?;
                }
                self.emit(Op::MakeList(items.len()), line);
            }
            Expr::Pose { items, line } => {
                if items.len() != 6 {
                    return Err(ScriptError::new(*line, format!("a pose has 6 numbers, this one {}", items.len())));
                }
                for item in items {
                    self.expr(item)?;
                }
                self.emit(Op::MakePose, *line);
            }
            Expr::Index { target, index, line } => {
                self.expr(target)?;
                self.expr(index)?;
                self.emit(Op::Index, *line);
            }
            Expr::Unary { op, operand, line } => {
                self.expr(operand)?;
                self.emit(Op::Unary(*op), *line);
            }
            Expr::Binary { op: op @ (BinOp::And | BinOp::Or), left, right, line } => {
                self.expr(left)?;
                let at = self.emit(Op::ShortCircuit { op: *op, to: 0 }, *line);
                self.expr(right)?;
                // The right side must itself be a boolean: `and` with true on the left gives it.
                self.emit(Op::Const(Value::Bool(*op == BinOp::And)), *line);
                self.emit(Op::Binary(*op), *line);
                let end = self.code.len();
                self.patch(at, end);
            }
            Expr::Binary { op, left, right, line } => {
                self.expr(left)?;
                self.expr(right)?;
                self.emit(Op::Binary(*op), *line);
            }
            Expr::Call { name, args, kwargs, line } => self.call(name, args, kwargs, *line)?,
            Expr::Run { thread, line } => {
                let f = self.thread(thread, *line)?;
                self.emit(Op::Run(f), *line);
            }
        }
        Ok(())
    }

    fn thread(&self, name: &str, line: u32) -> Result<usize, ScriptError> {
        match self.by_name.get(name) {
            Some(&f) if self.program.functions[f].is_thread => Ok(f),
            Some(_) => Err(ScriptError::new(line, format!("`{name}` is a function, not a thread"))),
            None => Err(ScriptError::new(line, format!("no thread `{name}`"))),
        }
    }

    fn call(&mut self, name: &str, args: &[Expr], kwargs: &[(String, Expr)], line: u32) -> Result<(), ScriptError> {
        let Some(&f) = self.by_name.get(name) else {
            if !is_builtin(name) {
                self.unknown.insert(name.to_string());
            }
            for a in args {
                self.expr(a)?;
            }
            for (_, v) in kwargs {
                self.expr(v)?;
            }
            let keywords = kwargs.iter().map(|(k, _)| k.clone()).collect();
            self.emit(Op::CallBuiltin { name: name.to_string(), args: args.len() + kwargs.len(), keywords }, line);
            return Ok(());
        };
        let function = &self.program.functions[f];
        if function.is_thread {
            return Err(ScriptError::new(line, format!("`{name}` is a thread: start it with `run {name}()`")));
        }
        let params = &function.params;
        if args.len() > params.len() {
            return Err(ScriptError::new(
                line,
                format!("`{name}` takes {} arguments, {} given", params.len(), args.len()),
            ));
        }
        // Arguments in parameter order.
        let mut ordered: Vec<Option<&Expr>> = vec![None; params.len()];
        for (slot, a) in ordered.iter_mut().zip(args) {
            *slot = Some(a);
        }
        for (key, v) in kwargs {
            let Some(i) = params.iter().position(|p| p == key) else {
                return Err(ScriptError::new(line, format!("`{name}` has no parameter `{key}`")));
            };
            if ordered[i].is_some() {
                return Err(ScriptError::new(line, format!("`{name}`: argument `{key}` given twice")));
            }
            ordered[i] = Some(v);
        }
        for (i, a) in ordered.iter().enumerate() {
            let a = a.ok_or_else(|| ScriptError::new(line, format!("`{name}` needs its argument `{}`", params[i])))?;
            self.expr(a)?;
        }
        self.emit(Op::Call { function: f, args: params.len() }, line);
        Ok(())
    }
}

fn statement_line(stmt: &Stmt) -> u32 {
    match stmt {
        Stmt::Assign { line, .. }
        | Stmt::Expr { line, .. }
        | Stmt::If { line, .. }
        | Stmt::While { line, .. }
        | Stmt::Return { line, .. }
        | Stmt::Break { line }
        | Stmt::Continue { line }
        | Stmt::Kill { line, .. }
        | Stmt::Join { line, .. }
        | Stmt::Halt { line } => *line,
    }
}

fn line_of(expr: &Expr) -> u32 {
    match expr {
        Expr::Var { line, .. }
        | Expr::Pose { line, .. }
        | Expr::Index { line, .. }
        | Expr::Unary { line, .. }
        | Expr::Binary { line, .. }
        | Expr::Call { line, .. }
        | Expr::Run { line, .. } => *line,
        Expr::List(items) => items.first().map_or(0, line_of),
        Expr::Int(_) | Expr::Float(_) | Expr::Bool(_) | Expr::Str(_) => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_follow_the_controller() {
        let c = Compiled::from_text(
            "def m():\n  global g = 1\n  top = 2\n  def f(a):\n    g = a\n    top = 3\n    mine = 4\n    local l = 5\n    return mine\n  end\n  f(1)\nend\n",
        )
        .unwrap();
        let f = c.functions.iter().find(|f| f.name == "f").unwrap();
        // `g` is declared global and `top` is assigned by the program's body: both global.
        assert_eq!(f.locals, ["a", "mine", "l"]);
        assert!(c.globals.contains(&"g".to_string()) && c.globals.contains(&"top".to_string()));
    }

    #[test]
    fn calls_are_resolved_and_unknown_functions_listed() {
        let c = Compiled::from_text(
            "def m():\n  def f(a, b):\n    return a - b\n  end\n  x = f(b=1, a=3)\n  frobnicate(x)\n  sync()\nend\n",
        )
        .unwrap();
        assert_eq!(c.unknown_functions, ["frobnicate"]);
        let err = Compiled::from_text("def m():\n  def f(a):\n  end\n  f(1, 2)\nend\n").unwrap_err();
        assert_eq!(err, ScriptError::new(4, "`f` takes 1 arguments, 2 given"));
        let err = Compiled::from_text("def m():\n  def f(a):\n  end\n  f(c=1)\nend\n").unwrap_err();
        assert!(err.message.contains("no parameter `c`"), "{err}");
        let err = Compiled::from_text("def m():\n  t = run nothing()\nend\n").unwrap_err();
        assert!(err.message.contains("no thread `nothing`"), "{err}");
        let err = Compiled::from_text("def m():\n  break\nend\n").unwrap_err();
        assert!(err.message.contains("outside a loop"), "{err}");
    }
}
